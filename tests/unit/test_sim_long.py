"""Long simulations (issue 3 "must show"), excluded from the default run: ``pytest -m slow tests/unit/test_sim_long.py``."""
import numpy as np
import pytest

from serow_lcd.log import LABEL_SLIP
from serow_lcd.pipeline.common import load_robot
from serow_lcd.sim.api import simulate
from serow_lcd.sim.scenario import list_scenarios


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["flat", "single-friction", "mixed-friction", "ice"])
def test_no_fall_in_120_s(scenario):
    assert scenario in list_scenarios()
    r = simulate(scenario, 120.0, seed=1, progress=False)
    assert not r.fell, f"{scenario}: fell at {r.fell_at_s} s"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_mixed_friction_60_s_covers_6_m_and_slips_mostly_on_low_friction(seed):
    r = simulate("mixed-friction", 60.0, seed=seed, progress=False)
    assert not r.fell
    assert r.distance_m >= 6.0
    low = r.shares_by_floor.get("mu<0.3")
    high = r.shares_by_floor.get("mu>=0.8")
    if low and high:
        assert low["slip"] > 2 * high["slip"]
    # label shares near the paper's 60/30/10 and slips "almost never" on high friction (issue 3); before the
    # support feedforward / ankle compliance / swing feedback: stable 29-43 %, slips 1.6-2.7 % on mu >= 0.8
    s = r.label_shares["all"]
    assert s["stable"] >= 0.5
    assert 0.25 <= s["no_contact"] <= 0.45
    assert high["slip"] < 0.01


@pytest.mark.slow
def test_ice_slips_under_load():
    r = simulate("ice", 40.0, seed=1, progress=False)
    assert not r.fell
    lab = np.concatenate([r.log.labels[k].label for k in r.log.labels])
    mu = np.concatenate([r.log.labels[k].mu for k in r.log.labels])
    fz = np.concatenate([r.log.labels[k].f_normal for k in r.log.labels])
    on_ice = (lab == LABEL_SLIP) & (mu <= 0.1)
    assert on_ice.sum() > 200
    assert np.median(fz[on_ice]) > 0.3 * load_robot("talos").weight_n
