import numpy as np
from conftest import random_log

from serow_lcd.log import interp_to


def test_between_slices_every_stream():
    log = random_log(1.0)
    t0 = log.base_imu.t_ns[100]
    part = log.between(t0, t0 + 200_000_000)
    assert len(part.base_imu) == 100 and len(part.mocap) == 20
    assert part.ft["left"].t_ns[0] == t0
    assert part.duration_s < 0.2


def test_rate_and_label_shares():
    log = random_log(1.0)
    assert abs(log.base_imu.rate_hz() - 500.0) < 1e-6
    sh = log.labels["left"].shares()
    assert abs(sum(sh.values()) - 1.0) < 1e-12 and set(sh) == {"stable", "no_contact", "slip"}


def test_interp_to():
    t = np.array([0, 10, 20], dtype=np.int64)
    v = np.array([[0.0], [1.0], [3.0]])
    assert np.allclose(interp_to(t, v, np.array([5, 15, 30])), [[0.5], [2.0], [3.0]])


def test_interp_columns_is_np_interp_bit_for_bit():
    from serow_lcd.log import interp_columns

    rng = np.random.default_rng(0)
    for trial in range(60):
        n, d = int(rng.integers(2, 80)), int(rng.integers(1, 12))
        x = np.sort(rng.normal(size=n) * 1e3)
        if trial % 3 == 0:
            x = np.round(x, -2)  # repeated stamps
        xd = np.concatenate([rng.uniform(x[0] - 50, x[-1] + 50, size=200), x])
        v = rng.normal(size=(n, d))
        if trial % 2:
            v = rng.normal(size=(n, 3 * d))[:, d:2 * d]  # a strided view, as a log's joint columns
        want = np.stack([np.interp(xd, x, v[:, k]) for k in range(d)], axis=1)
        assert np.array_equal(interp_columns(xd, x, v), want)
    assert interp_columns(xd[:0], x, v).shape == (0, d)  # no stamps to interpolate at
    v[0, 0] = np.nan  # non-finite values: np.interp itself
    assert np.array_equal(interp_columns(xd, x, v), np.stack([np.interp(xd, x, v[:, k]) for k in range(d)], 1),
                          equal_nan=True)


def test_all_finite_is_isfinite_all():
    from serow_lcd.log import all_finite

    cases = [np.zeros(0), np.ones((3, 4)), np.array([1.0, np.nan]), np.array([np.inf, -np.inf]), np.array([np.inf]),
             np.array([1e308, 1e308]), np.array([1, 2]), np.array([[0.0, -np.inf], [1.0, 2.0]])]
    assert [all_finite(a) for a in cases] == [bool(np.isfinite(a).all()) for a in cases]
    rng = np.random.default_rng(4)
    for trial in range(40):  # strided (N, D) views, as a log's fields: the matrix-vector path
        n, d = int(rng.integers(1, 300)), int(rng.integers(1, 12))
        a = rng.normal(size=(n, 3 * d))[:, d:2 * d] * 10.0 ** rng.integers(0, 300)
        if trial % 4:
            a[rng.integers(n), rng.integers(d)] = [np.nan, np.inf, -np.inf][trial % 3]
        assert all_finite(a) == bool(np.isfinite(a).all())
