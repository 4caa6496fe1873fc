import numpy as np
import pytest

from serow_lcd.log import (
    BaseStateStream,
    ImuStream,
    JointStream,
    LabelStream,
    Log,
    PoseStream,
    WrenchStream,
)
from serow_lcd.pipeline.common import load_robot


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    # compare's store of finished runs: never the user's ~/.cache (session scope: before module fixtures)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SEROW_LCD_CACHE", str(tmp_path_factory.mktemp("serow-cache")))
        yield


@pytest.fixture(autouse=True)
def _isolated_home(tmp_path_factory, monkeypatch):
    # evo (and others) write into HOME on first use: keep the user's home clean
    monkeypatch.setenv("HOME", str(tmp_path_factory.mktemp("home")))
    monkeypatch.setenv("MPLBACKEND", "Agg")


def random_log(duration_s=1.0, rate_hz=500.0, seed=0, joint_names=None, t0_ns=1_700_000_000_000_000_000,
               with_optional=True) -> Log:
    """A log of random (not physically consistent) values, for I/O tests."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * rate_hz)
    t = t0_ns + (np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    names = joint_names or ("leg_left_1_joint", "leg_left_2_joint", "torso_1_joint")
    j = len(names)

    def quats(m):
        q = rng.normal(size=(m, 4))
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    log = Log(
        base_imu=ImuStream(t_ns=t, omega=rng.normal(size=(n, 3)), accel=rng.normal(size=(n, 3)) + [0, 0, -9.81],
                           frame_id="imu_link"),
        joints=JointStream(t_ns=t, names=names, q=rng.normal(size=(n, j)), v=rng.normal(size=(n, j)),
                           tau=rng.normal(size=(n, j))),
        ft={f: WrenchStream(t_ns=t, force=rng.normal(size=(n, 3)) * 100, torque=rng.normal(size=(n, 3)),
                            frame_id=f"leg_{f}_6_link") for f in ("left", "right")},
        meta={"robot": "talos", "seed": seed},
    )
    if with_optional:
        tm = t[::5]
        log.foot_imu = {f: ImuStream(t_ns=t, omega=rng.normal(size=(n, 3)), accel=rng.normal(size=(n, 3)),
                                     frame_id=f"{f}_sole_link") for f in ("left", "right")}
        log.mocap = PoseStream(t_ns=tm, p_wb=rng.normal(size=(len(tm), 3)), quat_wb=quats(len(tm)))
        log.ground_truth = BaseStateStream(t_ns=t, p_wb=rng.normal(size=(n, 3)), quat_wb=quats(n),
                                           v_wb=rng.normal(size=(n, 3)), omega_b=rng.normal(size=(n, 3)))
        log.labels = {f: LabelStream(t_ns=t, label=rng.integers(0, 3, n), mu=rng.uniform(0.05, 1.2, n),
                                     f_normal=rng.uniform(0, 900, n)) for f in ("left", "right")}
    return log


@pytest.fixture
def make_log():
    return random_log


@pytest.fixture(scope="session")
def robot():
    """The TALOS model, built once for the whole run (tests must not change it)."""

    return load_robot("talos")


def truth_inputs(robot, log):
    """Estimator inputs of a log with its ground-truth contact labels as the contact source."""
    from serow_lcd.contact import get_source
    from serow_lcd.estimation.base import prepare_inputs

    return prepare_inputs(log, robot, get_source("truth", robot).batch(log))


@pytest.fixture(scope="session")
def bundled_log():
    """The bundled 20 s log, read once per session (tests crop it; they must not change it)."""
    from pathlib import Path

    from serow_lcd.io import read_log

    return read_log(Path(__file__).resolve().parents[1] / "data" / "talos_mixed_friction_20s.bag")
