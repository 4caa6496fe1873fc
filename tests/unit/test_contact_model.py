"""LCD model files: numpy inference against torch, metadata validation, shipped models."""
import json
import shutil

import numpy as np
import pytest
import torch

from serow_lcd.contact.features import FEATURES, REDUCED_FEATURES
from serow_lcd.contact.model import LcdModel, load_model, models_dir, sha256_file
from serow_lcd.contact.train import torch_from_model
from serow_lcd.errors import ConfigError


@pytest.fixture(scope="module")
def atlas():
    return load_model("lcd-atlas")


def test_numpy_matches_torch(atlas):
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    Z = np.abs(rng.normal(0, 0.5, (500, len(atlas.features))))
    with torch.no_grad():
        ref = torch_from_model(atlas).double()(torch.from_numpy(Z)).numpy()[:, 0]
    np.testing.assert_allclose(atlas.predict_scaled(Z, exact=True), ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(atlas.predict_scaled(Z), ref, rtol=0, atol=2e-5)        # float32 batch path
    one = np.array([atlas.predict_one_scaled(z) for z in Z[:50]])
    np.testing.assert_allclose(one, ref[:50], rtol=0, atol=1e-9)                      # streaming path
    assert 0.05 < np.mean(ref > 0.5) < 0.95       # the inputs exercise both classes


def test_shipped_models_metadata():
    data = models_dir().parent / "data" / "lcd"
    for name, feats in (("lcd-atlas", FEATURES), ("lcd-atlas-reduced", REDUCED_FEATURES)):
        m = load_model(name, expect_features=feats)
        tr = m.meta["training"]
        assert [f["name"] for f in tr["files"]] == ["ATLAS_21k_02ground.csv"]
        assert tr["files"][0]["sha256"] == sha256_file(data / "ATLAS_21k_02ground.csv")
        assert m.meta["seed"] == 0 and m.meta["recipe"]["epochs"] == 30 and m.meta["recipe"]["batch_size"] == 16
        assert m.meta["architecture"]["layers"] == [len(feats), 128, 128, 64, 128, 2]
        assert m.meta["metrics"]["train"]["sc_recall"] > 0.9
        assert len(m.meta["scaling"]["scale"]) == len(feats)


def _copy(tmp_path, name="lcd-atlas"):
    for ext in (".json", ".npz"):
        shutil.copy(models_dir() / f"{name}{ext}", tmp_path / f"{name}{ext}")
    return tmp_path / f"{name}.json"


def test_load_by_path_and_roundtrip(tmp_path, atlas):
    p = _copy(tmp_path)
    for arg in (p, str(p), str(tmp_path / "lcd-atlas"), str(tmp_path / "lcd-atlas.npz")):
        assert load_model(arg).features == atlas.features
    out = atlas.save(tmp_path / "again")
    again = load_model(out)
    for a, b in zip(again.W, atlas.W):
        np.testing.assert_array_equal(a, b)


def test_corrupt_weights_refused(tmp_path):
    p = _copy(tmp_path)
    w = tmp_path / "lcd-atlas.npz"
    data = bytearray(w.read_bytes())
    data[len(data) // 2] ^= 0xFF
    w.write_bytes(bytes(data))
    with pytest.raises(ConfigError, match="corrupt or does not belong"):
        load_model(p)


def test_corrupt_metadata_refused(tmp_path):
    p = _copy(tmp_path)
    p.write_text(p.read_text()[:-40])
    with pytest.raises(ConfigError, match="corrupt metadata"):
        load_model(p)


@pytest.mark.parametrize("edit, msg", [
    (lambda m: (m.update(features=m["features"][:-1]), m["scaling"].update(scale=m["scaling"]["scale"][:-1])),
     "layer 0 has weights"),
    (lambda m: m.update(features=["fz"] * 11 + ["bogus"]), "unknown feature"),
    (lambda m: m["scaling"].update(scale=[1.0] * 3), "one positive number per feature"),
    (lambda m: m.update(format_version=99), "format version 99"),
    (lambda m: m.update(format="other"), "not a serow-lcd model"),
])
def test_metadata_mismatch_refused(tmp_path, edit, msg):
    p = _copy(tmp_path)
    meta = json.loads(p.read_text())
    edit(meta)
    p.write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match=msg):
        load_model(p)


def test_missing_and_unknown(tmp_path):
    p = _copy(tmp_path)
    (tmp_path / "lcd-atlas.npz").unlink()
    with pytest.raises(ConfigError, match="missing"):
        load_model(p)
    with pytest.raises(ConfigError, match="no such model"):
        load_model("lcd-nonexistent")
    with pytest.raises(ConfigError, match="do not match"):
        load_model("lcd-atlas", expect_features=REDUCED_FEATURES)


def test_shipped_robust_models_provenance():
    # the defaults: every labelled robot (ATLAS, NAO, simulated TALOS walks with seeds disjoint from the
    # held-out walks: contact tests 11-13, estimator figures 1-3, the virtual-IMU bench 7), never a test file
    for name, feats in (("lcd-robust", FEATURES), ("lcd-robust-reduced", REDUCED_FEATURES), ("lcd-robust-fz", ("fz",))):
        m = load_model(name, expect_features=feats)
        files = m.meta["training"]["files"]
        assert sorted({f["robot"] for f in files}) == ["atlas", "nao", "talos"]
        assert {f["name"] for f in files if f["robot"] != "talos"} == {"ATLAS_21k_02ground.csv", "NAO_05ground.csv"}
        seeds = {(f["log_meta"]["scenario"], f["log_meta"]["seed"]) for f in files if f["robot"] == "talos"}
        assert seeds == {("mixed-friction", 21), ("mixed-friction", 23), ("single-friction", 22), ("ice", 24)}
        assert not {seed for _, seed in seeds} & {1, 2, 3, 7, 11, 12, 13}
        aug = m.meta["recipe"]["augmentation"]
        assert aug["gyro_noise_max"] == 0.08 and aug["mass_rel"] == 0.1 and aug["p_clean"] == 0.25
        assert m.meta["metrics"]["train"]["sc_recall"] > 0.9
        assert (models_dir() / f"{name}.npz").stat().st_size < 300_000


@pytest.mark.parametrize("n", [5, LcdModel.BLOCK_ROWS, LcdModel.BLOCK_ROWS + 1, 3 * LcdModel.BLOCK_ROWS + 17])
def test_batched_inference_in_blocks_is_bit_identical_to_one_product(n):
    """Blocks of rows (bounded memory on long logs) give exactly the probabilities of one matrix product."""
    m = load_model("lcd-robust")
    Z = np.random.default_rng(n).random((n, m._W32[0].shape[0])) * 2.0
    assert m.forward_logit0_f32(Z).tobytes() == m._logit0_f32(Z).tobytes()
