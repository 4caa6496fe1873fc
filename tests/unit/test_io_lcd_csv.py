from pathlib import Path

import numpy as np
import pytest

from serow_lcd.errors import LogError
from serow_lcd.io import read_lcd_csv, write_lcd_csv

BUNDLED = Path(__file__).resolve().parents[2] / "data" / "lcd"  # copied from the paper's repository, MIT


def test_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 12)) * 100
    y = rng.integers(0, 3, 200).astype(np.int8)
    write_lcd_csv(tmp_path / "a.csv", X, y)
    X2, y2 = read_lcd_csv(tmp_path / "a.csv")
    assert np.array_equal(X, X2) and np.array_equal(y, y2)


def test_reads_the_paper_dataset():
    X, y = read_lcd_csv(BUNDLED / "NAO_05ground.csv")
    assert X.shape == (7286, 12)
    assert abs(np.mean(y == 0) - 0.69) < 0.01
    assert np.all(X[y == 1, :6] == 0.0)  # no-contact rows carry a zero wrench


@pytest.mark.parametrize("text,msg", [
    ("", "empty file"),
    ("1,2,3\n", "line 1: expected 13 comma-separated columns"),
    ("1,2,3,4,5,6,7,8,9,10,11,12,0\n1,2,3,4,5,6,7,8,9,10,11,x,0\n", "line 2: a value is not a number"),
    ("1,2,3,4,5,6,7,8,nan,10,11,12,0\n", "line 1: column az is not finite"),
    ("1,2,3,4,5,6,7,8,9,10,11,12,3\n", "line 1: column label must be 0, 1 or 2"),
])
def test_bad_csv(tmp_path, text, msg):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(LogError, match=msg):
        read_lcd_csv(p)
