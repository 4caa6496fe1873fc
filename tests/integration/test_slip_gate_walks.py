"""The EKF slip gate on simulated TALOS walks: quiet on a flat walk without slips, firing on slips."""
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.contact import get_source
from serow_lcd.contact.base import nearest_labels
from serow_lcd.estimation.base import prepare_inputs
from serow_lcd.estimation.ekf import ContactEKF
from serow_lcd.evaluation import evaluate
from serow_lcd.io import read_log
from serow_lcd.sim.api import simulate

BUNDLED = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"


@pytest.fixture(scope="module")
def flat(robot):
    return simulate("flat", 5.0, seed=3, progress=False).log


def _run(robot, log, contact, **options):
    probs = None if contact is None else get_source(contact, robot).batch(log)
    ekf = ContactEKF(robot, **options)
    traj = ekf.run(prepare_inputs(log, robot, probs))
    return ekf, evaluate(traj, log.ground_truth, reference_name="ground_truth").ate_m["initial"]


def test_no_false_alarms_on_a_flat_walk(robot, flat):
    """No foot slips on the flat floor (0.2 % slip labels at most, at touchdowns): whatever the contact
    source trusts stands still, so the gate must not fire (the gate of 4b57587 fired 7 / 13 / 13 times)."""
    for contact in ("truth", "schmitt", "threshold"):
        ekf, _ = _run(robot, flat, contact)
        assert ekf.counters["gated"] == 0, (contact, ekf.gated_at)


def test_gate_catches_swing_feet_the_source_calls_stable(robot, flat):
    """Every p = 1: each swing foot moves while trusted; the gate must catch it and keep the base."""
    gated, e_on = _run(robot, flat, None)
    _, e_off = _run(robot, flat, None, gate=None)
    assert gated.counters["gated"] > 100 and e_on < 0.02 * e_off


def test_gate_fires_on_slips_of_the_bundled_mixed_friction_walk(robot):
    """The last 8 s of the bundled walk, where the feet slip on the low-friction patches: Schmitt calls
    sliding feet stable, the gate catches them (nearly all gated feet are labelled slipping or lifting) and
    the base error drops."""
    log = read_log(BUNDLED)
    t0 = log.time_span_ns()[0]
    log = log.between(t0 + 12_000_000_000, t0 + 20_000_000_000)
    ekf, e_on = _run(robot, log, "schmitt")
    _, e_off = _run(robot, log, "schmitt", gate=None)
    labels = np.array([nearest_labels(log, f, np.array([t]))[0] for t, f in ekf.gated_at])
    assert len(labels) > 30 and np.mean(labels != 0) > 0.9
    assert e_on < 0.8 * e_off, (e_on, e_off)
