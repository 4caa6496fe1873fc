"""The compiled (numba) back end against the numpy reference: SO(3) maps, leg kinematics, the LCD step and
the whole EKF, to 1e-9 on short synthetic logs; errors raised the same way. (The first run on a machine
compiles the kernels, ~20-30 s; numba caches them on disk for later runs.)"""
import itertools
from pathlib import Path

import numpy as np
import pytest

from serow_lcd import faults as F
from serow_lcd.contact import foot_samples, get_source
from serow_lcd.contact.model import LcdModel, load_model
from serow_lcd.errors import ConfigError
from serow_lcd.estimation.base import prepare_inputs
from serow_lcd.estimation.ekf import ContactEKF, EstimationError
from serow_lcd.estimation.models import LegKinematics
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.geometry import so3
from serow_lcd.jit import resolve_backend
from serow_lcd.robot import Robot

pytest.importorskip("numba")


@pytest.fixture(scope="module")
def logs(robot):
    return {sc: synthetic_log(robot, sc, duration_s=2.0, seed=4) for sc in ("step", "slip")}


def test_backend_choice(monkeypatch, robot):
    monkeypatch.delenv("SEROW_LCD_BACKEND", raising=False)
    assert resolve_backend() == "numba" and resolve_backend("numpy") == "numpy"
    monkeypatch.setenv("SEROW_LCD_BACKEND", "numpy")
    assert resolve_backend() == "numpy" and resolve_backend("numba") == "numba"
    monkeypatch.setenv("SEROW_LCD_BACKEND", "cuda")
    with pytest.raises(ConfigError, match="SEROW_LCD_BACKEND: unknown compute back end 'cuda'"):
        resolve_backend()
    with pytest.raises(ConfigError, match="backend: unknown compute back end 'fortran'"):
        ContactEKF(robot, backend="fortran")


def test_so3_maps_compile_unchanged():
    from serow_lcd.estimation import kernels

    rng = np.random.default_rng(0)
    for phi in [np.zeros(3), np.array([1e-9, 0, 0]), np.array([3.1, 0.02, -0.01])] + list(rng.normal(size=(5, 3))):
        assert np.array_equal(kernels._exp(phi), so3.exp(phi))
        assert np.array_equal(kernels._rjac(phi), so3.right_jacobian(phi))
        assert np.array_equal(kernels._log(so3.exp(phi)), so3.log(so3.exp(phi)))


@pytest.mark.parametrize("name", ["talos", "icub"])
def test_leg_kinematics_match(name):
    robot = Robot(name)
    a, b = LegKinematics(robot, backend="numpy"), LegKinematics(robot, backend="numba")
    assert b._k is not None and b._chain is not None  # the compiled path (compiled FK, no Pinocchio) under test
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = robot.reference_joints() + rng.normal(0, 0.2, robot.nj)
        fa, fb = a.measure(q), b.measure(q)
        assert np.allclose(fa.R_bi, fb.R_bi, atol=1e-14) and np.allclose(fa.p_bi, fb.p_bi, atol=1e-14)
        for f in robot.feet:
            ma, mb = fa.feet[f], fb.feet[f]
            for k in ("R_if", "p_if", "J_q"):
                assert np.allclose(getattr(ma, k), getattr(mb, k), atol=1e-13, rtol=0), (f, k)
            assert np.allclose(ma.Sigma, mb.Sigma, rtol=1e-12, atol=1e-20)
        assert np.array_equal(fb.packed_feet(robot.feet)[0, :3], fb.feet[robot.feet[0]].p_if)


def test_leg_kinematics_pinocchio_fallback(monkeypatch):
    """A model the compiled FK cannot hold (robot.chain refuses it: a continuous or spherical joint) keeps
    Pinocchio's frames under the compiled measurement; same numbers as the compiled FK to round-off."""
    robot = Robot("talos")
    fast = LegKinematics(robot, backend="numba")
    monkeypatch.setattr(robot.kinematic_model(), "chain", lambda: None)
    slow = LegKinematics(robot, backend="numba")
    assert slow._k is not None and slow._chain is None and fast._chain is not None
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = robot.reference_joints() + rng.normal(0, 0.2, robot.nj)
        assert np.allclose(slow.measure(q).buf, fast.measure(q).buf, rtol=1e-12, atol=1e-14)


def _window_model(window=3, seed=2):
    """A temporal model (the current and 2 previous samples) with random weights: covers the window path."""
    base = load_model("lcd-atlas")
    rng = np.random.default_rng(seed)
    d = len(base.features) * window
    sizes = [d, 128, 128, 64, 128, 2]
    W = [rng.normal(0, 0.3, (a, b)) for a, b in itertools.pairwise(sizes)]
    b = [rng.normal(0, 0.1, n) for n in sizes[1:]]
    return LcdModel(W, b, dict(base.meta, window=window, name="window3"))


@pytest.mark.parametrize("kind", ["lcd-atlas", "lcd-reduced", "window"])
def test_lcd_step_matches(robot, logs, kind):
    log = logs["step"]
    if kind == "window":
        model, name = _window_model(), "lcd"
    else:
        model, name = (None, "lcd-reduced") if kind == "lcd-reduced" else (kind, "lcd")
    a = get_source(name, robot, model=model, backend="numpy")
    b = get_source(name, robot, model=model, backend="numba")
    assert b._kern is not None
    first, spread = {}, []
    for foot in robot.feet:
        s = foot_samples(log, foot, need_imu=True)
        pa = [a.step(foot, int(t), *(x[i] for x in (s.f_ft, s.tau_ft, s.accel_foot, s.omega_foot)))
              for i, t in enumerate(s.t_ns)]
        pb = [b.step(foot, int(t), *(x[i] for x in (s.f_ft, s.tau_ft, s.accel_foot, s.omega_foot)))
              for i, t in enumerate(s.t_ns)]
        spread.append(np.ptp(pa))
        assert np.allclose(pa, pb, atol=1e-9, rtol=0), (kind, foot, np.abs(np.subtract(pa, pb)).max())
        first[foot] = (s, pb[0])
        if b._kern is not None:  # the compiled batch: the step's float64 forward pass over the log
            _, X = b.channels(log, foot)
            assert np.allclose(b.predict_channels(X, foot), pa, atol=1e-9, rtol=0)
            assert np.allclose(a.predict_channels(X, foot), pa, atol=1e-4, rtol=0)  # numpy's batch: float32
    assert max(spread) > 0.1  # the log moves the probability
    b.reset()  # forgets the debiasing and the window: the first sample again, given as lists
    foot = robot.feet[0]
    s, p_first = first[foot]
    p0 = b.step(foot, 0, *(list(x[0]) for x in (s.f_ft, s.tau_ft, s.accel_foot, s.omega_foot)))
    assert p0 == pytest.approx(p_first, abs=1e-12)


@pytest.mark.parametrize("kind, backend", [(k, b) for k in ("lcd-atlas", "lcd-reduced", "window")
                                           for b in ("numba", "numpy")] + [("schmitt", None)])
def test_observe_then_latest_is_the_step(robot, logs, kind, backend):
    """``observe`` (the state, no forward pass) then ``latest`` equals ``step`` bit for bit, read at every
    sample or only at every fifth (the state moves on between reads): the LCD's own split (compiled and numpy,
    a temporal model among them) and the base class's for a source without one; 1.0 before any sample."""
    log = logs["slip"]
    if kind == "schmitt":  # no back end: the base class's observe / latest
        make = lambda: get_source("schmitt", robot)  # noqa: E731
    else:
        model, name = (_window_model(), "lcd") if kind == "window" else \
            ((None, "lcd-reduced") if kind == "lcd-reduced" else (kind, "lcd"))
        make = lambda: get_source(name, robot, model=model, backend=backend)  # noqa: E731
    a, b = make(), make()
    for foot in robot.feet:
        assert b.latest(foot) == 1.0
        s = foot_samples(log, foot, need_imu=True)
        for i, t in enumerate(s.t_ns):
            x = [v[i] for v in (s.f_ft, s.tau_ft, s.accel_foot, s.omega_foot)]
            p = a.step(foot, int(t), *x)
            b.observe(foot, int(t), *x)
            if i % 5 == 4 or i == len(s.t_ns) - 1:
                assert b.latest(foot) == p, (kind, foot, i)
    b.reset()
    assert b.latest(robot.feet[0]) == 1.0


def _truth(robot, log):
    return get_source("truth", robot).batch(log)


@pytest.mark.parametrize("opts", [{}, {"kin_update_hz": None}, {"gate": None, "weighting": "binary"}])
def test_ekf_backends_agree(robot, logs, opts):
    for sc, log in logs.items():
        inputs = prepare_inputs(log, robot, _truth(robot, log) if sc == "step" else None)
        a = ContactEKF(robot, backend="numpy", **opts)
        b = ContactEKF(robot, backend="numba", **opts)
        ta, tb = a.run(inputs), b.run(inputs)
        assert ta.info == tb.info, sc
        assert np.allclose(ta.p_wb, tb.p_wb, atol=1e-9, rtol=0), (sc, np.abs(ta.p_wb - tb.p_wb).max())
        assert np.allclose(ta.quat_wb, tb.quat_wb, atol=1e-9, rtol=0)
        assert np.allclose(ta.v_wb, tb.v_wb, atol=1e-9, rtol=0)
        assert np.allclose(ta.cov_diag, tb.cov_diag, rtol=1e-6, atol=1e-15)
        assert np.allclose(ta.b_g, tb.b_g, atol=1e-9) and np.allclose(ta.b_a, tb.b_a, atol=1e-9)
        assert np.allclose(a.covariance, b.covariance, rtol=1e-6, atol=1e-15)
        na, nb = a.nominal(), b.nominal()
        for f in robot.feet:
            assert np.allclose(na["feet"][f][1], nb["feet"][f][1], atol=1e-9)
        # the streaming estimate of the last row equals the batch row
        e = b.estimate()
        assert np.allclose(e.p_wb, tb.p_wb[-1], atol=1e-12) and np.allclose(e.cov_diag, tb.cov_diag[-1], rtol=1e-12)


def test_extra_process_noise_in_both_backends(robot, logs):
    """A caller's extra process-noise diagonal (variance per second) enters the prediction the same way."""
    log = logs["step"]
    inputs = prepare_inputs(log, robot, _truth(robot, log))
    out = {}
    for be in ("numpy", "numba"):
        ekf = ContactEKF(robot, backend=be)
        ekf.start(inputs)
        P0 = ekf.covariance
        q = np.zeros(ekf.n)
        q[:3] = 1e-4  # rad^2/s on the orientation
        ekf._propagate(ekf.t + 10_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]), q_extra=q)
        out[be] = ekf.covariance
        base = ContactEKF(robot, backend=be)
        base.start(inputs)
        base._propagate(base.t + 10_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]))
        d = out[be][:3, :3] - base.covariance[:3, :3]
        assert np.allclose(np.diag(d), 1e-6, rtol=1e-6) and out[be][0, 0] > P0[0, 0]
    assert np.allclose(out["numpy"], out["numba"], rtol=1e-9, atol=1e-18)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_update_errors(robot, logs, backend):
    log = logs["step"]
    inputs = prepare_inputs(log, robot, _truth(robot, log))
    ekf = ContactEKF(robot, backend=backend, gate=None)
    ekf.start(inputs)
    frame = ekf.kin.measure(inputs.q_j[0])
    bad = ekf.kin.measure(inputs.q_j[0])
    bad.feet[robot.feet[0]].p_if[0] = np.nan  # a view of the packed array in the numba back end
    bad.packed = None
    before = ekf.nominal()
    with pytest.raises(EstimationError, match="non-finite correction"):
        ekf._update(bad, {f: 1.0 for f in robot.feet})
    assert np.array_equal(ekf.nominal()["p"], before["p"])
    P = ekf.covariance
    P[6, 6] = -1.0  # not positive definite (the velocity, unseen by the kinematic rows)
    ekf.Pc = P
    with pytest.raises(EstimationError, match="not positive definite"):
        ekf._update(frame, {f: 1.0 for f in robot.feet})


def test_point_foot_backends_agree():
    """A robot with one point foot (3-D contact, no orientation rows): both back ends agree."""
    from serow_lcd.robot import RobotConfig

    cfg = RobotConfig.load("talos")
    cfg.feet["left"].contact = "point"
    robot = Robot(cfg)
    log = synthetic_log(robot, "step", duration_s=1.5, seed=6)
    inputs = prepare_inputs(log, robot, _truth(robot, log))
    a, b = ContactEKF(robot, backend="numpy"), ContactEKF(robot, backend="numba")
    assert a.n == 15 + 3 + 6
    ta, tb = a.run(inputs), b.run(inputs)
    assert ta.info == tb.info
    assert np.allclose(ta.p_wb, tb.p_wb, atol=1e-9, rtol=0) and np.allclose(ta.quat_wb, tb.quat_wb, atol=1e-9)
    assert np.allclose(a.covariance, b.covariance, rtol=1e-6, atol=1e-15)


BAG = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"
# the fault variants of the bundled walk (faults at 1 s into the 3 s slice): each takes its own path in both
# back ends (the compiled event paths only for clean samples)
FAULTS = {"clean": lambda w: w,
          "imu-gap": lambda w: F.drop(w, "base_imu", 1.0, 0.3),
          "joint-gap": lambda w: F.drop(w, "joint_states", 1.0, 0.3),
          "clipped": lambda w: F.clip_imu(w, 1.5 * 9.81)}


@pytest.fixture(scope="module")
def walk(robot):
    """4 s to 7 s of the bundled walk (walking, feet slipping on the mixed floor)."""
    from serow_lcd.io import read_log

    return read_log(BAG, config=robot.config).between(4_000_000_000, 7_000_000_000)


@pytest.mark.parametrize("hz", [100.0, None], ids=["100Hz", "every-sample"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_ekf_backends_agree_on_the_bundled_walk(robot, walk, fault, hz):
    """The bundled log with LCD probabilities, clean and with each fault the EKF handles, kinematic updates
    at 100 Hz and at every joint sample: the two back ends to 1e-9 m, the same counters (gate included)."""
    log = FAULTS[fault](walk)
    inputs = prepare_inputs(log, robot, get_source("lcd", robot).batch(log))
    a, b = ContactEKF(robot, backend="numpy", kin_update_hz=hz), ContactEKF(robot, backend="numba", kin_update_hz=hz)
    ta, tb = a.run(inputs), b.run(inputs)
    assert ta.info == tb.info
    key = {"clean": "kin_updates", "imu-gap": "imu_gaps", "joint-gap": "kin_gaps", "clipped": "imu_saturated"}[fault]
    assert tb.info[key] >= 1  # the fault is seen
    assert np.array_equal(ta.t_ns, tb.t_ns)
    assert np.allclose(ta.p_wb, tb.p_wb, atol=1e-9, rtol=0), (fault, np.abs(ta.p_wb - tb.p_wb).max())
    assert np.allclose(ta.quat_wb, tb.quat_wb, atol=1e-9, rtol=0) and np.allclose(ta.v_wb, tb.v_wb, atol=1e-9, rtol=0)
    assert np.allclose(ta.cov_diag, tb.cov_diag, rtol=1e-6, atol=1e-15)
    assert a.gated_at == b.gated_at


def test_slip_gate_decisions_agree(robot, walk):
    """A stricter gate (it fires, and feet are released again): both back ends gate the same feet at the same
    stamps and end at the same trajectory."""
    inputs = prepare_inputs(walk, robot, get_source("lcd", robot).batch(walk))
    opts = {"gate": 0.9, "gate_release": 0.5, "kin_update_hz": None}
    a, b = ContactEKF(robot, backend="numpy", **opts), ContactEKF(robot, backend="numba", **opts)
    ta, tb = a.run(inputs), b.run(inputs)
    assert tb.info["gated"] >= 5 and ta.info == tb.info and a.gated_at == b.gated_at
    assert np.allclose(ta.p_wb, tb.p_wb, atol=1e-9, rtol=0)
