"""The streaming driver (contact step + EKF step, sample by sample) against the batch run."""
from pathlib import Path

import numpy as np
import pytest

from serow_lcd import faults as F
from serow_lcd.errors import SerowError
from serow_lcd.estimation.base import initial_state, prepare_inputs
from serow_lcd.estimation.synthetic import synthetic_log
from serow_lcd.pipeline.run import run
from serow_lcd.pipeline.stream import StreamingEstimator, stream_log


@pytest.fixture(scope="module")
def log(robot):
    return synthetic_log(robot, "step", duration_s=2.0, seed=5)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_stream_equals_batch_exact_source(robot, log, backend):
    """With a memoryless threshold source the two paths compute the same numbers: equal to round-off."""
    if backend == "numba":
        pytest.importorskip("numba")
    b = run(log, contact="schmitt", robot=robot, estimator_options={"backend": backend}).trajectory
    res = stream_log(log, robot=robot, contact="schmitt", backend=backend)
    s = res.trajectory
    assert np.array_equal(s.t_ns, b.t_ns) and s.info == b.info
    assert np.allclose(s.p_wb, b.p_wb, atol=1e-12, rtol=0)
    assert np.allclose(s.quat_wb, b.quat_wb, atol=1e-12, rtol=0)
    assert np.allclose(s.v_wb, b.v_wb, atol=1e-12, rtol=0)
    assert np.allclose(s.cov_diag, b.cov_diag, rtol=1e-9, atol=1e-18)
    assert res.n_imu == len(log.base_imu) and res.timings_s["cpu_s"] > 0
    assert s.info["kin_updates"] > 50 and s.info["reanchors"] >= 1  # the foot lifts and lands


def test_stream_equals_batch_lcd(robot, log):
    """LCD: the batch runs its network in float32 in the numpy back end (logits within ~1e-5 of float64) and
    the step's float64 forward pass in the numba one, the streaming step in float64; the trajectories agree
    to well below a micrometre."""
    b = run(log, contact="lcd", robot=robot).trajectory
    s = stream_log(log, robot=robot, contact="lcd").trajectory
    assert np.array_equal(s.t_ns, b.t_ns)
    assert s.info["reanchors"] == b.info["reanchors"] and s.info["kin_updates"] == b.info["kin_updates"]
    assert np.abs(s.p_wb - b.p_wb).max() < 1e-6


def test_streaming_estimator_by_hand(robot, log):
    """The online API: the same calls by hand give the stream_log rows; truth cannot stream."""
    est = StreamingEstimator(robot, contact="threshold", kin_update_hz=None)
    inputs = prepare_inputs(log, robot, None)
    init = initial_state(inputs, robot)
    est.initialize(init)  # init.omega_i: the gyro reading at t0
    ft = log.ft
    for i in range(200):
        t = int(inputs.imu.t_ns[i])
        est.imu(t, inputs.imu.omega[i], inputs.imu.accel[i])
        for f in robot.feet:
            p = est.foot(f, int(ft[f].t_ns[i]), ft[f].force[i], ft[f].torque[i])
            assert 0.0 <= p <= 1.0
        est.joints(int(inputs.t_kin_ns[i]), inputs.q_j[i])
    x = est.estimate()
    ref = stream_log(log.between(int(log.base_imu.t_ns[0]), int(log.base_imu.t_ns[199]) + 1), robot=robot,
                     contact="threshold", kin_update_hz=None, init=init).trajectory
    assert x.t_ns == ref.t_ns[-1]
    assert np.allclose(x.p_wb, ref.p_wb[-1], atol=1e-12)
    with pytest.raises(SerowError, match="truth"):
        StreamingEstimator(robot, contact="truth").foot("left", 0, np.zeros(3), np.zeros(3))


BAG = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"


@pytest.fixture(scope="module")
def walk(robot):
    """4 s to 7 s of the bundled walk."""
    from serow_lcd.io import read_log

    return read_log(BAG, config=robot.config).between(4_000_000_000, 7_000_000_000)


FAULTS = {"clean": lambda w: w, "imu-gap": lambda w: F.drop(w, "base_imu", 1.0, 0.3),
          "joint-gap": lambda w: F.drop(w, "joint_states", 1.0, 0.3),
          "clipped": lambda w: F.clip_imu(w, 1.5 * 9.81)}


@pytest.mark.parametrize("hz", [None, 100.0], ids=["every-sample", "100Hz"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_stream_equals_batch_on_the_bundled_walk(robot, walk, fault, hz):
    """The streaming driver (compiled event paths for clean samples) against the batch run (compiled stretches
    of IMU samples at 100 Hz), at every joint sample and at 100 Hz, clean and with each fault the EKF handles:
    the same rows to round-off."""
    log = FAULTS[fault](walk)
    b = run(log, contact="schmitt", robot=robot, checks=False, estimator_options={"kin_update_hz": hz}).trajectory
    s = stream_log(log, robot=robot, contact="schmitt", kin_update_hz=hz).trajectory
    assert np.array_equal(s.t_ns, b.t_ns) and s.info == b.info
    assert np.allclose(s.p_wb, b.p_wb, atol=1e-12, rtol=0) and np.allclose(s.v_wb, b.v_wb, atol=1e-12, rtol=0)
    assert np.allclose(s.cov_diag, b.cov_diag, rtol=1e-9, atol=1e-18)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("hz", [None, 100.0, 250.0], ids=["every-sample", "100Hz", "250Hz"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_batch_run_equals_the_per_sample_loop(robot, walk, fault, hz, backend):
    """ContactEKF.run (straight from the arrays; with numba, stretches of IMU samples between kinematic
    updates in one kernel call) against the per-sample loop over iter_samples and step(): bit for bit, the
    same counters, the same gated feet."""
    from serow_lcd.contact import get_source

    if backend == "numba":
        pytest.importorskip("numba")
    log = FAULTS[fault](walk)
    inputs = prepare_inputs(log, robot, get_source("schmitt", robot).batch(log))
    _assert_run_is_the_per_sample_loop(robot, inputs, kin_update_hz=hz, backend=backend)


@pytest.mark.parametrize("hz", [None, 100.0, 50.0], ids=["every-sample", "100Hz", "50Hz"])
def test_batch_run_equals_the_per_sample_loop_on_a_real_log(hz):
    """The real iCub excerpt (IMU stamps jittering over ~500 interval lengths, more joint than IMU samples):
    ContactEKF.run bit for bit the per-sample loop."""
    from serow_lcd.contact import get_source
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.common import load_robot

    pytest.importorskip("numba")
    robot = load_robot("icub_genova04")
    log = read_log(Path(__file__).resolve().parents[2] / "data" / "icub_com_sinusoid_6s.bag", config=robot.config)
    inputs = prepare_inputs(log, robot, get_source("threshold", robot).batch(log))
    _assert_run_is_the_per_sample_loop(robot, inputs, kin_update_hz=hz)


def _per_sample_loop(ekf, inputs):
    """The trajectory of ``ekf`` stepped over iter_samples(inputs), rows recorded as run() records them."""
    from serow_lcd.estimation.base import ImuSample, iter_samples

    init = ekf.start(inputs)
    t0 = int(init.t_ns)
    buf, pending = ekf.row_buffer(inputs, t0), None
    for smp in iter_samples(inputs, saturation=ekf.saturation):
        if pending is not None and smp.t_ns > pending:
            buf.add(ekf)
            pending = None
        ekf.step(smp)
        if smp.__class__ is ImuSample:
            if smp.t_ns >= t0:
                pending = smp.t_ns
        elif ekf._blind and ekf.t == smp.t_ns:
            buf.add(ekf)
    if pending is not None:
        buf.add(ekf)
    return ekf.rows_trajectory(buf, init, inputs.contact_source)


def _assert_run_is_the_per_sample_loop(robot, inputs, **opts):
    """ContactEKF(**opts).run(inputs) against step() over iter_samples, rows recorded as run() records them."""
    from serow_lcd.estimation.ekf import ContactEKF

    a = ContactEKF(robot, **opts).run(inputs)
    b = _per_sample_loop(ContactEKF(robot, **opts), inputs)
    assert a.info == b.info and b.info["kin_updates"] > 10
    for name in ("t_ns", "p_wb", "quat_wb", "v_wb", "cov_diag", "b_g", "b_a"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.parametrize("what", ["joint", "probability", "imu"])
def test_batch_run_rejects_a_bad_sample_inside_a_stretch(robot, walk, what):
    """A bad sample among the decimated joint samples and plain IMU samples of a compiled stretch: the batch
    run raises the per-sample loop's one-line error, naming the same sample."""
    import dataclasses

    from serow_lcd.contact import get_source
    from serow_lcd.errors import LogError
    from serow_lcd.estimation.base import iter_samples
    from serow_lcd.estimation.ekf import ContactEKF

    pytest.importorskip("numba")
    inputs = prepare_inputs(walk, robot, get_source("schmitt", robot).batch(walk))
    k = len(inputs.t_kin_ns) // 2 + 2  # a decimated joint sample at 100 Hz (not on the fifth-sample grid)
    if what == "joint":
        q = inputs.q_j.copy()
        q[k, 3] = np.nan
        inputs = dataclasses.replace(inputs, q_j=q)
    elif what == "probability":
        f = robot.feet[0]
        p = inputs.p_stable[f].copy()
        p[k] = 1.5
        inputs = dataclasses.replace(inputs, p_stable=dict(inputs.p_stable, **{f: p}))
    else:
        om = inputs.imu.omega.copy()
        om[len(om) // 2 + 2, 1] = np.inf
        inputs = dataclasses.replace(inputs, imu=dataclasses.replace(inputs.imu, omega=om))
    with pytest.raises(LogError) as batch:
        ContactEKF(robot, kin_update_hz=100.0).run(inputs)
    ekf = ContactEKF(robot, kin_update_hz=100.0)
    ekf.start(inputs)
    with pytest.raises(LogError) as loop:
        for smp in iter_samples(inputs, saturation=ekf.saturation):
            ekf.step(smp)
    assert str(batch.value) == str(loop.value)
    assert ("contact probability" if what == "probability" else "joints" if what == "joint" else "base_imu") in str(
        batch.value)


@pytest.mark.parametrize("hz", [None, 100.0], ids=["every-sample", "100Hz"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_one_call_kinematic_update_equals_the_kernels_one_by_one(robot, walk, fault, hz):
    """The kinematic update in one compiled call (kernels.kin_step, the streaming joints()) and the batch loop
    compiled (kernels.run_events, run()) against the same filter calling the measurement, the gate and the
    update kernels one after the other (``_fused`` off: joints() step by step, run() with its IMU stretches):
    bit for bit, the same counters and gated feet. A tight slip gate (level 0.5) makes feet fail it, so the
    gate's decision in Python after a kernel's exit is exercised too."""
    from serow_lcd.contact import get_source
    from serow_lcd.estimation.ekf import ContactEKF

    pytest.importorskip("numba")
    log = FAULTS[fault](walk)
    inputs = prepare_inputs(log, robot, get_source("schmitt", robot).batch(log))
    opts = dict(kin_update_hz=hz, gate=0.5, gate_release=0.3, backend="numba")

    def loop(fused: bool):
        ekf = ContactEKF(robot, **opts)
        assert ekf._fused
        ekf._fused = fused
        return _per_sample_loop(ekf, inputs), ekf.gated_at

    ref, ref_gated = loop(False)
    one, one_gated = loop(True)
    a = ContactEKF(robot, **opts)
    batch = a.run(inputs)
    b = ContactEKF(robot, **opts)
    b._fused = False
    steps = b.run(inputs)
    assert ref.info["gated"] > 0 and ref.info["kin_updates"] > 10
    assert one_gated == ref_gated == a.gated_at == b.gated_at
    for tr in (one, batch, steps):
        assert tr.info == ref.info
        for name in ("t_ns", "p_wb", "quat_wb", "v_wb", "cov_diag", "b_g", "b_a"):
            assert np.array_equal(getattr(tr, name), getattr(ref, name)), name


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("hz", [None, 100.0, 50.0], ids=["every-sample", "100Hz", "50Hz"])
@pytest.mark.parametrize("fault", ["clean", "joint-gap"])
def test_contact_on_demand_gives_the_same_trajectory(robot, walk, fault, hz, backend):
    """stream_log with P(stable) computed only when a kinematic update reads it (observe_foot, the default)
    against P(stable) at every F/T sample (foot): the same rows bit for bit, the same counters; and
    ContactEKF.kin_update_due foretells every update joints() runs."""
    if backend == "numba":
        pytest.importorskip("numba")
    log = FAULTS[fault](walk)
    lazy = stream_log(log, robot=robot, contact="lcd", kin_update_hz=hz, backend=backend).trajectory
    every = stream_log(log, robot=robot, contact="lcd", kin_update_hz=hz, backend=backend,
                       contact_on_demand=False).trajectory
    assert lazy.info == every.info and lazy.info["kin_updates"] > 10
    for name in ("t_ns", "p_wb", "quat_wb", "v_wb", "cov_diag", "b_g", "b_a"):
        assert np.array_equal(getattr(lazy, name), getattr(every, name)), name
    from serow_lcd.contact import get_source
    from serow_lcd.estimation.base import KinematicsSample, iter_samples
    from serow_lcd.estimation.ekf import ContactEKF

    inputs = prepare_inputs(log, robot, get_source("schmitt", robot).batch(log))
    ekf = ContactEKF(robot, kin_update_hz=hz, backend=backend)
    ekf.start(inputs)
    due = []
    for smp in iter_samples(inputs, saturation=ekf.saturation):
        if smp.__class__ is KinematicsSample:
            before = ekf.counters["kin_updates"]
            foretold = ekf.kin_update_due(smp.t_ns)
            ekf.step(smp)
            due.append((foretold, ekf.counters["kin_updates"] > before))
        else:
            ekf.step(smp)
    assert all(a == b for a, b in due) and sum(b for _, b in due) > 10


@pytest.mark.parametrize("hz", [None, 100.0], ids=["every-sample", "100Hz"])
def test_batch_run_raises_the_loops_error_when_an_update_fails(robot, walk, hz):
    """Finite but absurd accelerations (1e160 m/s^2) from mid-log on: the covariance overflows and the next
    kinematic update fails inside the compiled batch loop; run() raises the per-sample loop's error, naming the
    same stamp."""
    import dataclasses

    from serow_lcd.contact import get_source
    from serow_lcd.estimation.base import iter_samples
    from serow_lcd.estimation.ekf import ContactEKF, EstimationError

    pytest.importorskip("numba")
    inputs = prepare_inputs(walk, robot, get_source("schmitt", robot).batch(walk))
    ac = inputs.imu.accel.copy()
    ac[len(ac) // 2:, 0] = 1e160
    inputs = dataclasses.replace(inputs, imu=dataclasses.replace(inputs.imu, accel=ac))
    with np.errstate(all="ignore"), pytest.raises(EstimationError) as batch:
        ContactEKF(robot, kin_update_hz=hz).run(inputs)
    ekf = ContactEKF(robot, kin_update_hz=hz)
    ekf.start(inputs)
    with np.errstate(all="ignore"), pytest.raises(EstimationError) as loop:
        for smp in iter_samples(inputs, saturation=ekf.saturation):
            ekf.step(smp)
    assert str(batch.value) == str(loop.value) and "not positive definite" in str(batch.value)


@pytest.mark.parametrize("hz", [None, 100.0], ids=["every-sample", "100Hz"])
def test_stream_lcd_on_a_real_log_without_foot_imus(hz):
    """The real iCub excerpt has no foot IMU: stream_log prepares the log as the LCD batch does (virtual foot
    IMUs) and gives the batch run's rows (stamps kept, as the streaming driver feeds them) to round-off; the
    probabilities on demand give the same rows bit for bit."""
    from serow_lcd.io import read_log
    from serow_lcd.pipeline.common import load_robot

    pytest.importorskip("numba")
    robot = load_robot("icub_genova04")
    log = read_log(Path(__file__).resolve().parents[2] / "data" / "icub_com_sinusoid_6s.bag", config=robot.config)
    s = stream_log(log, robot=robot, contact="lcd", kin_update_hz=hz).trajectory
    e = stream_log(log, robot=robot, contact="lcd", kin_update_hz=hz, contact_on_demand=False).trajectory
    b = run(log, robot=robot, contact="lcd", checks=False, stamps="keep", estimator_options={"kin_update_hz": hz}).trajectory
    assert s.info == e.info == b.info and s.info["kin_updates"] > 50
    assert np.array_equal(s.p_wb, e.p_wb) and np.array_equal(s.cov_diag, e.cov_diag)
    assert np.array_equal(s.t_ns, b.t_ns) and np.allclose(s.p_wb, b.p_wb, atol=1e-9, rtol=0)
