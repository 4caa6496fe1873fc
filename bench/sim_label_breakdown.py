"""Label breakdown of a simulated walk per gait phase: which stable-contact condition fails, and where.

    python bench/sim_label_breakdown.py [SCENARIO] [DURATION_S] [SEED]      (default: flat 20 1)

Simulates the walk with the noise-free signals kept (``simulate(..., keep_truth=True)``), splits each foot's
samples into swing / touchdown (first 60 ms of a loaded run) / stance / lift-off (last 60 ms), and prints per
phase the label shares and, among the loaded samples that are not stable, the share failing each condition
(friction cone, CoP in the support polygon, |v_sole|, |omega_sole|), their median normal force over m g and
the share with the CoP on the heel side. Then the no-contact samples that carry load, and the slips on
mu >= 0.8 by phase and cause. It is the diagnosis behind the gait changes in docs/simulation.md.
"""

import sys
import time

import numpy as np

from serow_lcd.robot import Robot
from serow_lcd.sim.api import simulate
from serow_lcd.sim.labels import LabelThresholds, contact_conditions

sc = sys.argv[1] if len(sys.argv) > 1 else "flat"
dur = float(sys.argv[2]) if len(sys.argv) > 2 else 20.0
seed = int(sys.argv[3]) if len(sys.argv) > 3 else 1
c0 = time.process_time()
t0 = time.perf_counter()
r = simulate(sc, dur, seed, progress=False, keep_truth=True)
cpu = time.process_time() - c0
rb = Robot("talos")
th = LabelThresholds()
mg = rb.weight_n
print(
    f"{sc} seed {seed} {r.duration_s:.0f}s fell={r.fell} path {r.distance_m:.2f} wall {time.perf_counter() - t0:.1f} cpu {cpu:.1f} x_cpu {r.duration_s / cpu:.2f}"
)
s = r.label_shares["all"]
print("shares all: " + " ".join(f"{k} {100 * v:.1f}%" for k, v in s.items()))
for k, v in r.shares_by_floor.items():
    print(f"  [{k}] " + " ".join(f"{kk} {100 * vv:.1f}%" for kk, vv in v.items()))
W = 30  # samples of 2 ms: 60 ms windows
tot = {}
for foot in ("left", "right"):
    T = r.truth
    L = r.log.labels[foot]
    f = T[f"{foot}_sole_force"]
    tau = T[f"{foot}_sole_torque"]
    v = T[f"{foot}_sole_v"]
    w = T[f"{foot}_sole_omega"]
    mu = L.mu
    lab = L.label
    fc = rb.config.feet[foot]
    hl, hw = fc.length_m / 2, fc.width_m / 2
    fz = f[:, 2]
    c = contact_conditions(f, tau, v, w, mu, hl, hw, th)
    loaded, cone, poly, vok, wok, copx = (c[k] for k in ("loaded", "in_cone", "in_poly", "v_ok", "w_ok", "cop_x"))
    # phases from the contact: loaded runs
    n = len(fz)
    phase = np.array(["swing"] * n, dtype=object)
    i = 0
    # contact runs with some hysteresis: a run = loaded samples, gaps < 10 samples merged
    idx = np.flatnonzero(loaded)
    runs = []
    if len(idx):
        st = idx[0]
        pv = idx[0]
        for j in idx[1:]:
            if j - pv > 10:
                runs.append((st, pv))
                st = j
            pv = j
        runs.append((st, pv))
    for a, b in runs:
        phase[a : b + 1] = "stance"
        phase[a : min(a + W, b + 1)] = "touchdown"
        phase[max(b + 1 - W, a + W) : b + 1] = "liftoff"
        # gaps inside a run
    phase[(phase != "swing") & ~loaded] = phase[(phase != "swing") & ~loaded]  # keep
    d = dict(
        phase=phase,
        lab=lab,
        fz=fz,
        loaded=loaded,
        cone=cone,
        poly=poly,
        vok=vok,
        wok=wok,
        copx=copx,
        mu=mu,
        vxy=np.hypot(v[:, 0], v[:, 1]),
        wn=np.linalg.norm(w, axis=1),
        vn=np.linalg.norm(v, axis=1),
    )
    for kk, vv in d.items():
        tot.setdefault(kk, []).append(vv)
d = {k: np.concatenate(v) for k, v in tot.items()}
N = len(d["lab"])
print(
    f"\n{'phase':<10}{'share':>7}{'stable':>8}{'nocont':>8}{'slip':>7} | fail among loaded non-stable: {'cone':>6}{'cop':>6}{'|v|':>6}{'|w|':>6}  Fz/mg(unst. loaded) copx<0(heel)"
)
for ph in ("swing", "touchdown", "stance", "liftoff"):
    m = d["phase"] == ph
    if not m.any():
        continue
    lab = d["lab"][m]
    ul = m & d["loaded"] & (d["lab"] != 0)
    nu = max(ul.sum(), 1)
    print(
        f"{ph:<10}{100 * m.sum() / N:>6.1f}%{100 * np.mean(lab == 0):>7.1f}%{100 * np.mean(lab == 1):>7.1f}%{100 * np.mean(lab == 2):>6.1f}% | "
        f"{'':>38}{100 * np.sum(ul & ~d['cone']) / nu:>6.1f}{100 * np.sum(ul & ~d['poly']) / nu:>6.1f}{100 * np.sum(ul & ~d['vok']) / nu:>6.1f}{100 * np.sum(ul & ~d['wok']) / nu:>6.1f}"
        f"  {np.median(d['fz'][ul]) / mg if ul.any() else float('nan'):>5.2f} {100 * np.sum(ul & (d['copx'] < 0)) / nu:>5.1f}%  (n unstable-loaded {ul.sum()}, {100 * ul.sum() / m.sum():.1f}% of phase)"
    )
# no-contact samples with load
nc = d["lab"] == 1
print(
    f"\nno-contact samples: {100 * nc.mean():.1f}% of all; loaded {100 * np.mean(d['loaded'][nc]):.1f}% of them; Fz>0.1mg {100 * np.mean(d['fz'][nc] > 0.1 * mg):.1f}%"
)
hi = d["mu"] >= 0.8
sl = (d["lab"] == 2) & hi
print(
    f"slips on mu>=0.8: {100 * sl.sum() / max(hi.sum(), 1):.2f}% of such samples; by phase: "
    + ", ".join(
        f"{ph} {100 * np.sum(sl & (d['phase'] == ph)) / max(sl.sum(), 1):.0f}%"
        for ph in ("touchdown", "stance", "liftoff")
    )
)
print(
    f"  slip cause on mu>=0.8: vxy>=0.05 {100 * np.mean(d['vxy'][sl] >= 0.05):.0f}%  outside cone {100 * np.mean(~d['cone'][sl]):.0f}%; median Fz/mg {np.median(d['fz'][sl]) / mg:.2f}"
)
# stance durations
print(f"loaded share {100 * d['loaded'].mean():.1f}%")
