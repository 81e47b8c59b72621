"""Execute the walkthrough notebook so it cannot rot."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.timeout(300)
def test_walkthrough_notebook_runs(tmp_path):
    nb = nbformat.read(NOTEBOOKS / "01_walkthrough.ipynb", as_version=4)
    NotebookClient(nb, timeout=240, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    outputs = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                      for o in c.get("outputs", []))
    assert "scans; laser" in outputs and "true relative pose" in outputs
    assert "accepted=True" in outputs and "<Axes" not in outputs  # no stray repr of a plot
