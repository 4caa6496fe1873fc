from pathlib import Path

import pytest

BUNDLED = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"


@pytest.fixture(scope="session")
def bundled_log():
    """The bundled 20 s log, read once per session (tests crop it; they must not change it)."""
    from serow_lcd.io import read_log

    return read_log(BUNDLED)
