"""Execute the place-recognition notebook on the real Intel log (skipped without the data)."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "02_place_recognition_real_log.ipynb"


@pytest.mark.timeout(300)
def test_place_recognition_notebook_runs(intel_path, tmp_path, monkeypatch):
    monkeypatch.setenv("MCSMATCH_DATASETS", str(intel_path.parents[1]))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=240, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.get("outputs", []))
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code"
                 for o in c.get("outputs", []))
    assert "300 scans" in text and "recall_at_1m=" in text and "recognised" in text
    assert "same ids: True" in text and "rejected:" in text
    assert images >= 4
