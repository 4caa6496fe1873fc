"""The signal maths of serow_lcd.diagnostics: resampling masks, box filters, rates from rotations,
sub-sample cross-correlation, Wahba's problem, the report's levels."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from serow_lcd.diagnostics import signals as S
from serow_lcd.diagnostics.report import CheckReport, Finding
from serow_lcd.geometry import so3


def _smooth_noise(n, seed, width=15):
    rng = np.random.default_rng(seed)
    return S.box(S.box(rng.normal(size=(n, 3)), width), width)


def test_resample_masks_gaps_and_outside_span():
    t = np.array([0, 10, 20, 30, 100, 110, 120, 130], dtype=np.int64)  # a 70-ns gap, median period 10
    v = t.astype(float)[:, None]
    dst = np.array([-5, 5, 25, 50, 115, 200], dtype=np.int64)
    out, ok = S.resample(t, v, dst, gap_factor=5.0)
    assert ok.tolist() == [False, True, True, False, True, False]
    assert out[1, 0] == pytest.approx(5.0) and out[4, 0] == pytest.approx(115.0)


def test_box_and_relative_std_are_unit_free():
    x = _smooth_noise(500, 1) + [0.0, 0.0, 9.81]
    assert S.box(np.ones((7, 2)), 3) == pytest.approx(np.ones((7, 2)))
    assert S.moving_rel_std(x, 25) == pytest.approx(S.moving_rel_std(x / 9.81, 25))


def test_logs_and_body_rates():
    R = Rotation.random(200, random_state=3).as_matrix()
    small = np.array([so3.exp(0.5 * so3.log(r)) for r in R])
    assert S.logs(small) == pytest.approx(np.array([so3.log(r) for r in small]), abs=1e-9)
    w = np.array([0.3, -0.2, 0.5])  # constant body rate: R(t) = R0 exp(w t)
    dt = 0.005
    seq = np.array([R[0] @ so3.exp(w * k * dt) for k in range(100)])
    rates = S.body_rates(seq, dt, 4)
    assert np.isnan(rates[:2]).all() and np.isnan(rates[-2:]).all()
    assert rates[2:-2] == pytest.approx(np.tile(w, (96, 1)), abs=1e-9)


@pytest.mark.parametrize("delay", [0.0, 3.3, -7.6])
def test_xcorr_finds_a_sub_sample_delay(delay):
    n = 2000
    base = _smooth_noise(n + 40, 2)
    t = np.arange(n + 40, dtype=float)
    y = np.stack([np.interp(t - delay, t, base[:, j]) for j in range(3)], axis=1)[20:-20]
    x = base[20:-20]
    ok = np.ones(n, dtype=bool)
    ok[300:500] = False  # a masked stretch must not bias it
    lag, c, _lag2, c2 = S.xcorr_peak(x, ok, y, np.ones(n, dtype=bool), 50)
    assert lag == pytest.approx(delay, abs=0.15) and c > 0.99 and c2 < c


def test_xcorr_reports_a_rival_whole_periods_away_on_a_periodic_signal():
    t = np.arange(3000)
    x = np.sin(2 * np.pi * t / 100.0)
    ok = np.ones(len(t), dtype=bool)
    lag, c, lag2, c2 = S.xcorr_peak(x, ok, x, ok, 250, min_sep=20)
    k = (lag - lag2) / 100.0
    assert abs(k - round(k)) < 0.01 and round(k) != 0 and c2 > 0.99 * c


def test_wahba_recovers_a_rotation_and_prefers_the_smallest_with_one_vector():
    R = Rotation.from_rotvec([0.3, -1.2, 0.7]).as_matrix()
    B = np.random.default_rng(4).normal(size=(50, 3))
    assert S.wahba(B @ R.T, B) == pytest.approx(R, abs=1e-9)
    g = np.tile([0.0, 0.0, 1.0], (10, 1))
    tilt = Rotation.from_rotvec([0.1, 0.0, 0.0]).as_matrix()
    R1 = S.wahba(g @ tilt.T, g, prior=1e-3)  # rotation about z is unobservable: the prior picks none
    _axis, ang = S.axis_angle_deg(R1)
    assert ang == pytest.approx(np.degrees(0.1), abs=0.05)


def test_advance_and_quarters():
    x = np.arange(10.0)
    ok = np.ones(10, dtype=bool)
    y, m = S.advance(x, ok, 3)
    assert y[:7].tolist() == x[3:].tolist() and not m[7:].any() and m[:7].all()
    y, m = S.advance(x, ok, -2)
    assert y[2:].tolist() == x[:-2].tolist() and not m[:2].any()
    parts = S.quarters(ok, 4)
    assert sum(p.sum() for p in parts) == 10 and not (parts[0] & parts[1]).any()


def test_report_levels_and_strict():
    rep = CheckReport(log="x", robot="talos", duration_s=1.0)
    rep.add("a.b", "info", "base_imu", "fine")
    rep.add("c.d", "warning", "joints", "hm", value=1.0)
    assert rep.ok and rep.failed() == [] and [f.id for f in rep.failed(strict=True)] == ["c.d"]
    rep.add("e.f", "error", "mocap", "bad")
    assert not rep.ok and rep.to_dict()["counts"] == {"info": 1, "warning": 1, "error": 1}
    assert "error    e.f" in rep.summary().splitlines()[1]
    with pytest.raises(ValueError):
        Finding(id="x", level="fatal", subject="", message="")


def _xcorr_direct(x, mx, y, my, max_lag, min_overlap=0.5):
    """The normalised cross-correlation of xcorr_peak's docstring, lag by lag with plain sums (the reference
    for its FFT path)."""
    x = np.where(mx[:, None], x.reshape(len(x), -1), 0.0)
    y = np.where(my[:, None], y.reshape(len(y), -1), 0.0)
    n, out, counts = len(x), [], []
    for k in range(-max_lag, max_lag + 1):
        a, b = (slice(0, n - k), slice(k, n)) if k >= 0 else (slice(-k, n), slice(0, n + k))
        both = mx[a] & my[b]
        counts.append(both.sum())
        xa, yb = x[a][both], y[b][both]
        out.append(np.sum(xa * yb) / np.sqrt(max(np.sum(xa * xa) * np.sum(yb * yb), 1e-300)))
    counts = np.array(counts)
    return np.where(counts >= min_overlap * max(counts[max_lag], 1), out, -1.0)


@pytest.mark.parametrize("seed", range(6))
def test_xcorr_fft_path_equals_the_direct_sums(seed):
    """The FFT of length next_fast_len(n + L) (no wrap-around at the searched lags) gives the correlation of
    the direct sums at every lag, hence the same peak and rival, on masked signals with a known shift."""
    rng = np.random.default_rng(seed)
    n, L, shift = int(rng.integers(300, 1500)), int(rng.integers(5, 120)), int(rng.integers(-40, 40))
    d = int(rng.integers(1, 4))
    base = _smooth_noise(n + 100, seed, width=int(rng.integers(3, 20)))[:, :d]
    x, y = base[50:50 + n], base[50 + shift:50 + shift + n]
    mx, my = rng.random(n) > 0.1, np.ones(n, dtype=bool)
    mx[int(rng.integers(0, n // 2)):][:int(rng.integers(0, n // 4))] = False
    ref = _xcorr_direct(x, mx, y, my, L)
    lag, c, lag2, c2 = S.xcorr_peak(x, mx, y, my, L, min_sep=10)
    i = int(np.argmax(ref))
    assert round(lag) == i - L and c == pytest.approx(ref[i], abs=1e-12)
    if abs(shift) <= L - 1:
        assert round(lag) == -shift  # y[t] = x[t + shift]: x[t] meets y[t - shift]
    peaks = np.flatnonzero((ref[1:-1] > ref[:-2]) & (ref[1:-1] >= ref[2:])) + 1
    peaks = peaks[np.abs(peaks - i) >= 10]
    if len(peaks):
        assert c2 == pytest.approx(ref[peaks].max(), abs=1e-12)


def test_box_and_t_products_match_their_reference_formulas():
    rng = np.random.default_rng(5)
    for (n, w), d in [((n, w), d) for n, w in [(1, 3), (4, 9), (50, 3), (50, 8), (1000, 21)] for d in (3, 32)]:
        x = rng.normal(size=(n, d))  # 32 columns: the column-major running sums
        h = (w | 1) // 2
        c = np.concatenate([np.zeros((1, d)), np.cumsum(x, axis=0)])
        i = np.arange(n)
        lo, hi = np.clip(i - h, 0, n), np.clip(i + h + 1, 0, n)
        assert np.array_equal(S.box(x, w), (c[hi] - c[lo]) / (hi - lo)[:, None])  # bit for bit
    A, B = rng.normal(size=(2, 300, 3, 3))
    assert np.array_equal(S.t_products(A, B), np.einsum("nji,njk->nik", A, B))


@pytest.mark.parametrize("seed", range(3))
def test_offset_on_a_stretch_equals_the_offset_on_the_whole_grid(seed):
    """uncertainty() correlates each quarter on its own stretch of the grid (the quarter and the search range
    on each side): the same offset and correlation as on the whole grid, the gyro shifted by the same centre."""
    from serow_lcd.diagnostics.clocks import measure_offset

    rng = np.random.default_rng(seed)
    n, dt = 4000, 0.005
    w = _smooth_noise(n + 40, seed, width=9) * 5.0
    pred, gyro = w[20:20 + n], w[17:17 + n]  # the gyro 3 samples (15 ms) ahead
    ok = np.ones(n, dtype=bool)
    part = np.zeros(n, dtype=bool)
    a = int(rng.integers(0, n - 1000))
    part[a:a + 1000] = True
    R = np.eye(3)
    whole = measure_offset(pred, part, gyro, ok, dt, 0.1, R, 0.012)
    pad = int(np.ceil(0.1 / dt)) + 1
    cut = measure_offset(pred, part, gyro, ok, dt, 0.1, R, 0.012, slice(max(0, a - pad), a + 1000 + pad))
    assert whole.measured and cut.measured and cut.offset_s == pytest.approx(whole.offset_s, abs=1e-12)
    assert cut.corr == pytest.approx(whole.corr, abs=1e-12)
