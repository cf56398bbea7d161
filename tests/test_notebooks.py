"""The notebooks run as they are stored (without outputs), so they never rot."""

import shutil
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


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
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


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_reads_runs_written_by_the_logging_api(path, tmp_path):
    """The notebooks' reading code, unchanged, on recordings written by ``open_recording``: the
    first cell's ``record`` is tests/logged_record.py's, which appends each run's samples to a
    recording of the public logging API rather than letting ``simulate`` write it."""
    notebook = nbformat.read(path, as_version=4)
    first = next(cell for cell in notebook.cells if cell.cell_type == "code")
    assert "from simulate import Run, record\n" in first.source
    first.source = first.source.replace("from simulate import Run, record\n",
                                        "from simulate import Run\nfrom logged_record import record\n")
    # and, at the end, proof that the runs read are the logging API's
    notebook.cells.append(nbformat.v4.new_code_cell(  # (simulate's own runs have no 'simulator' entry)
        "assert runs and all(run.metadata.get('simulator') == run.metadata['formulation'] for run in runs.values())"))
    shutil.copy(Path(__file__).with_name("logged_record.py"), tmp_path)
    client = NotebookClient(notebook, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs
              if output.output_type == "error"]
    assert not errors
