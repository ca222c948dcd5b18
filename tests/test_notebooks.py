"""Every notebook (``notebooks/*.py``, jupytext percent scripts) executes cleanly in a kernel.

Each script is converted with jupytext and run with nbclient in a fresh ``python3`` kernel, in
quick mode (``LEAP_OPT_QUICK=1``) and with a temporary working directory so that nothing is
written into the repository.
"""

from __future__ import annotations

from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.py"))

jupytext = pytest.importorskip("jupytext")
nbclient = pytest.importorskip("nbclient")


def _stderr_text(nb) -> str:
    """Everything the notebook's cells wrote to stderr."""
    return "".join(output.get("text", "") for cell in nb.cells if cell.cell_type == "code"
                   for output in cell.get("outputs", [])
                   if output.get("output_type") == "stream" and output.get("name") == "stderr")


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LEAP_OPT_QUICK", "1")  # the kernel inherits this process's environment
    # a headless machine's usual setting: the notebooks choose the inline backend themselves
    monkeypatch.setenv("MPLBACKEND", "Agg")

    nb = jupytext.read(path)
    client = nbclient.NotebookClient(nb, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError naming the failing cell

    code_cells = [cell for cell in nb.cells if cell.cell_type == "code"]
    assert code_cells, f"{path.name} has no code cells"
    errors = [output for cell in code_cells for output in cell.outputs
              if output.get("output_type") == "error"]
    assert not errors
    # the kernel's warnings do not reach pytest's filterwarnings = error: check them here
    stderr = _stderr_text(nb)
    assert "Warning" not in stderr, stderr
    # the figures display inline (the plotting cells produce images)
    images = [output for cell in code_cells for output in cell.outputs
              if "image/png" in output.get("data", {})]
    assert images, f"{path.name} displayed no figures"
