"""The walkthrough notebook runs from top to bottom (so that it never rots)."""
from pathlib import Path

import nbformat
from nbclient import NotebookClient

NB = Path(__file__).resolve().parents[2] / "notebooks" / "walkthrough.ipynb"
BUNDLED = Path(__file__).resolve().parents[2] / "data" / "talos_mixed_friction_20s.bag"


def test_walkthrough_notebook_executes(tmp_path, monkeypatch):
    assert BUNDLED.is_file(), "the bundled log is part of the project"
    monkeypatch.setenv("SEROW_LCD_NOTEBOOK_OUT", str(tmp_path))
    nb = nbformat.read(NB, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "| ekf | lcd |" in outputs and "figures in" in outputs
    assert (tmp_path / "compare" / "compare.md").is_file()
    # base error, contact and top view, plus the two zooms on the worst-slip seconds
    assert len(list((tmp_path / "compare").glob("*.png"))) == 5
