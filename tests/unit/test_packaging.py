"""pyproject.toml's package list is true to the tree, so a wheel carries every subpackage and the shipped models.
(.ci/run builds the wheel, installs it without -e into a fresh venv and runs the main job from there.)"""
from __future__ import annotations

from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[2]


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_subpackage_is_listed():
    tree = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "serow_lcd").rglob("__init__.py")}
    listed = set(_setuptools()["packages"])
    assert tree - listed == set(), f"add to [tool.setuptools] packages in pyproject.toml: {sorted(tree - listed)}"
    mapped = {k for k in listed - tree}
    assert mapped == set(_setuptools()["package-dir"]), f"listed but neither in the tree nor mapped: {mapped}"


def test_shipped_models_are_package_data():
    st = _setuptools()
    src = ROOT / st["package-dir"]["serow_lcd.models"]
    assert (src / "__init__.py").is_file()
    globs = st["package-data"]["serow_lcd.models"]
    for stem in {p.stem for p in src.glob("*.json")}:
        for ext in (".json", ".npz"):
            assert any((src / (stem + ext)).match(g) for g in globs), f"{stem}{ext} would not be in the wheel"
