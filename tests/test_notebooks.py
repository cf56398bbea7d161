"""The notebooks run as they are stored (without outputs), so they never rot."""

import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_the_two_tours():
    assert {p.name for p in NOTEBOOKS} >= {"pendulum_drift.ipynb", "vehicle.ipynb"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_stored_without_outputs(path):
    notebook = nbformat.read(path, as_version=4)
    for cell in notebook.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name}: clear the outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path):
    notebook = nbformat.read(path, as_version=4)
    start = time.monotonic()
    client = NotebookClient(notebook, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    elapsed = time.monotonic() - start
    errors = [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs
              if output.output_type == "error"]
    assert not errors
    # every cell that draws shows its figure (importing analyze must not replace the inline backend)
    plotting = [cell for cell in notebook.cells if cell.cell_type == "code" and ("plt." in cell.source
                                                                              or "figures." in cell.source)]
    assert plotting
    for cell in plotting:
        images = [output for output in cell.outputs if output.output_type in ("display_data", "execute_result")
                  and "image/png" in output.get("data", {})]
        assert images, f"{path.name}: no figure shown by the cell starting {cell.source.splitlines()[0]!r}"
    assert elapsed < 60, f"{path.name} took {elapsed:.0f} s; keep a notebook under ~30 s"
