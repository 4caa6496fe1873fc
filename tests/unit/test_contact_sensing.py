"""What a log or CSV has -> the model that fits; contact CSV layouts; the contact command; augmentation."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from serow_lcd.cli import main
from serow_lcd.contact.augment import Augmentation
from serow_lcd.contact.model import (
    DEFAULT_FZ_MODEL,
    DEFAULT_MODEL,
    DEFAULT_REDUCED_MODEL,
    load_model,
)
from serow_lcd.contact.profiles import FIXED_UNITS
from serow_lcd.contact.sensing import (
    default_model_for,
    log_channels,
    model_for,
    normal_force_only,
)
from serow_lcd.errors import SerowError
from serow_lcd.io.contact_csv import read_contact_csv
from serow_lcd.io.lcd_csv import read_lcd_csv
from serow_lcd.log import WrenchStream

ROOT = Path(__file__).resolve().parents[2]
NAO05 = ROOT / "data" / "lcd" / "NAO_05ground.csv"


def _normal_only(log):
    ft = {f: WrenchStream(s.t_ns, force=np.column_stack([np.zeros((len(s), 2)), s.force[:, 2]]),
                          torque=np.zeros((len(s), 3)), frame_id=s.frame_id) for f, s in log.ft.items()}
    return replace(log, ft=ft)


def test_normal_force_only_logs_get_the_normal_force_model(make_log):
    log = make_log(0.2)
    assert not normal_force_only(log, "left")
    assert log_channels(log)[0][:6] == ("fx", "fy", "fz", "tx", "ty", "tz")
    nf = _normal_only(log)
    assert normal_force_only(nf, "left") and normal_force_only(nf, "right")
    ch, why = log_channels(nf)
    assert ch == ("fz", "ax", "ay", "az", "wx", "wy", "wz") and "normal force only" in why
    assert model_for(ch, None, why) == DEFAULT_REDUCED_MODEL
    with pytest.raises(SerowError, match=f"model 'lcd-atlas' reads fx, fy, tx, ty, tz but the F/T of foot 'left' "
                                         f"carry the normal force only .*use --model {DEFAULT_REDUCED_MODEL}"):
        model_for(ch, load_model("lcd-atlas"), why)
    assert default_model_for(("fz",)) == DEFAULT_FZ_MODEL
    assert default_model_for(("fx", "fy", "fz", "tx", "ty", "tz", "ax", "ay", "az", "wx", "wy", "wz")) == DEFAULT_MODEL
    with pytest.raises(SerowError, match="no normal force"):
        model_for(("fx",), None, where="x.csv")


def test_contact_csv_layouts(tmp_path):
    X, y = read_lcd_csv(NAO05)
    X, y = X[:50], y[:50]
    full = tmp_path / "NAO_full.csv"
    np.savetxt(full, np.column_stack([X, y]), delimiter=",", fmt="%.9g")
    c = read_contact_csv(full)
    np.testing.assert_allclose(c.X, X, rtol=1e-8)
    assert c.labels.tolist() == y.tolist() and len(c.present) == 12 and c.t_ns is None
    fz = tmp_path / "NAO_fz.csv"
    fz.write_text("t,Fz,label\n" + "".join(f"{0.01 * i},{X[i, 2]},{y[i]}\n" for i in range(50)))
    c = read_contact_csv(fz)
    assert c.present == ("Fz",) and np.all(c.X[:, [0, 1, 3, 4, 5, 6, 7, 8, 9, 10, 11]] == 0)
    assert c.t_ns[1] == 10_000_000
    for text, msg in (("Fz,ax,ay\n1,2,3\n", "has ax ay but not all of ax ay az"),
                      ("Fx,Fy\n1,2\n", "no Fz column"),
                      ("Fz,speed\n1,2\n", "header column 'speed' is not one of"),
                      ("1,2,3\n", "line 1: 3 columns without a header"),
                      ("Fz,label\n1,3\n", "line 2: column label must be 0, 1 or 2"),
                      ("Fz\n1\nnan\n", "line 3: column Fz is not finite")):
        p = tmp_path / "NAO_bad.csv"
        p.write_text(text)
        with pytest.raises(SerowError, match=msg):
            read_contact_csv(p)


def test_contact_command_on_csvs(tmp_path, capsys):
    X, y = read_lcd_csv(NAO05)
    full = tmp_path / "NAO_part.csv"
    np.savetxt(full, np.column_stack([X[:400], y[:400]]), delimiter=",", fmt="%.9g")
    out = tmp_path / "p.csv"
    assert main(["contact", str(full), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"model {DEFAULT_MODEL}" in text and "SC recall" in text
    rows = out.read_text().splitlines()
    assert rows[0] == "foot,sample,p_stable,label" and len(rows) == 401
    p = np.array([float(r.split(",")[2]) for r in rows[1:]])
    direct = load_model(DEFAULT_MODEL).predict_raw(X[:400], FIXED_UNITS["nao"])
    np.testing.assert_allclose(p, direct, atol=2e-6)
    fz = tmp_path / "NAO_fz.csv"
    fz.write_text("Fz\n" + "".join(f"{v}\n" for v in X[:100, 2]))
    assert main(["contact", str(fz), "--out", str(out)]) == 0
    assert f"model {DEFAULT_FZ_MODEL}" in capsys.readouterr().out
    assert out.read_text().splitlines()[0] == "foot,sample,p_stable"
    assert main(["contact", str(fz), "--out", str(out), "--model", "lcd-atlas"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "reads fx, fy, tx, ty, tz, ax" in err and f"--model {DEFAULT_FZ_MODEL}" in err
    odd = tmp_path / "ROBOT_x.csv"
    odd.write_text("Fz\n1\n")
    assert main(["contact", str(odd), "--out", str(out)]) == 2
    assert "robot" in capsys.readouterr().err


def test_augmentation_is_seeded_and_keeps_zero_channels():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(2000, 12))
    X[:, [0, 1, 3, 4, 5]] = 0.0                     # normal force only
    a = Augmentation(chunk_rows=100)
    A1 = a.apply(X, [1200, 800], np.random.default_rng(5))
    A2 = a.apply(X, [1200, 800], np.random.default_rng(5))
    np.testing.assert_array_equal(A1, A2)
    assert np.all(A1[:, [0, 1, 3, 4, 5]] == 0.0)
    d = A1 - X
    assert 0.01 < np.std(d[:, 9:]) < 0.08 and np.abs(d[:, 2] / X[:, 2]).max() > 0.02
    clean = Augmentation(p_clean=1.0).apply(X, [2000], np.random.default_rng(1))
    np.testing.assert_array_equal(clean, X)
    with pytest.raises(SerowError, match="segments cover"):
        a.apply(X, [100], np.random.default_rng(0))
    with pytest.raises(SerowError, match="out of range"):
        Augmentation(mass_rel=1.5)


def test_training_with_augmentation_records_it(tmp_path):
    from serow_lcd.contact.train import train_lcd

    res = train_lcd([NAO05], tmp_path / "m", epochs=1, augment="robust", features=("fz",))
    meta = load_model(res.model_path).meta
    aug = meta["recipe"]["augmentation"]
    assert aug["gyro_noise_max"] == 0.08 and aug["chunk_rows"] == 500 and "redrawn every epoch" in aug["per"]
    plain = train_lcd([NAO05], tmp_path / "n", epochs=1, features=("fz",))
    assert "augmentation" not in load_model(plain.model_path).meta["recipe"]
    assert load_model(plain.model_path).meta["weights_sha256"] != meta["weights_sha256"]
