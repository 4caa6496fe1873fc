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
