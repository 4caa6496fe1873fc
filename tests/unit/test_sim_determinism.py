"""Same seed, same content; another seed, another log."""
import pytest

from serow_lcd.errors import ConfigError
from serow_lcd.sim.api import simulate


def test_same_seed_same_log_other_seed_differs():
    a = simulate("mixed-friction", 2.5, seed=11, progress=False)
    b = simulate("mixed-friction", 2.5, seed=11, progress=False)
    c = simulate("mixed-friction", 2.5, seed=12, progress=False)
    assert a.log.equals(b.log)
    assert a.log.meta["floor"] == b.log.meta["floor"]
    assert not a.log.equals(c.log)


def test_bad_arguments():
    with pytest.raises(ConfigError, match="duration"):
        simulate("flat", -1.0, seed=1, progress=False)
    with pytest.raises(ConfigError, match="seed"):
        simulate("flat", 1.0, seed=-3, progress=False)
    with pytest.raises(ConfigError, match="no such scenario"):
        simulate("moon", 1.0, seed=1, progress=False)
