"""Every notebook in notebooks/ runs top to bottom on CPU (outputs are not committed)."""

import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
  assert NOTEBOOKS, "notebooks/ has no .ipynb"


# notebooks that compile the full scene ASB check run in the slow set (CI: -m slow)
# (and the two arm notebooks with QP-gradient and arm-map compiles: 45 s of the plain run)
# (and the torque map: its interval Newton-Euler bisection compiles for ~40 s on 2 cores)
SLOW_NOTEBOOKS = {"asb_cutterhead.ipynb", "paper_experiments.ipynb", "tune_damping.ipynb",
                  "ivs_arm.ipynb", "torque_map.ipynb"}


@pytest.mark.parametrize("path", [
    pytest.param(p, marks=pytest.mark.slow) if p.name in SLOW_NOTEBOOKS else p
    for p in NOTEBOOKS], ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
  nb = nbformat.read(path, as_version=4)
  assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), (
      f"{path.name} has committed outputs; clear them")
  client = NotebookClient(nb, timeout=600, kernel_name="python3",
                          resources={"metadata": {"path": str(tmp_path)}})
  client.execute()
