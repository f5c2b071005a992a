"""Notebooks are committed clean: outputs only in ``# NBVAL_CHECK_OUTPUT`` cells, no saved widget state."""

import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_five_notebooks():
    assert len(NOTEBOOKS) == 5


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_committed_without_outputs_or_widget_state(path):
    nb = json.loads(path.read_text())
    assert "widgets" not in nb.get("metadata", {}), (
        f"{path.name} carries saved widget state (clear it)"
    )
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] != "code":
            continue
        checked = "# NBVAL_CHECK_OUTPUT" in "".join(cell["source"])
        if checked:
            assert cell.get("outputs") and cell.get("execution_count"), (
                f"{path.name} cell {i}: checked cell lacks output"
            )
            assert all(o["output_type"] == "stream" for o in cell["outputs"]), (
                f"{path.name} cell {i}: non-text output"
            )
        else:
            assert not cell.get("outputs"), f"{path.name} cell {i} has committed outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_no_execution_timestamps(path):
    """A notebook carries no record of when it was run (Jupyter's per-cell ``execution`` metadata)."""
    nb = json.loads(path.read_text())
    stamped = [i for i, cell in enumerate(nb["cells"]) if "execution" in cell.get("metadata", {})]
    assert not stamped, (
        f"{path.name} cells {stamped} carry execution timestamps (clear the cells' metadata)"
    )
