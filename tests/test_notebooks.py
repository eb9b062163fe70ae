"""Every notebook runs at toy size (JAXQNAV_NOTEBOOK_QUICK=1) and is committed without outputs; opened
without it, a notebook runs at its real sizes."""

from pathlib import Path

import pytest

# every test here runs a script or a notebook end to end
pytestmark = pytest.mark.slow

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
# Seconds per cell at toy size (a guard against a hang: each whole notebook
# runs in well under a minute alone on two cores).
TIMEOUT_S = {"01_quickstart.ipynb": 120, "02_sweep_analysis.ipynb": 120, "03_success_heatmaps.ipynb": 120,
             "04_own_world.ipynb": 120}


def test_notebooks_found():
    assert {p.name for p in NOTEBOOKS} >= set(TIMEOUT_S)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes_at_toy_size(path, tmp_path, monkeypatch):
    nb = nbformat.read(path, as_version=4)
    code_cells = [c for c in nb.cells if c.cell_type == "code"]
    assert all(not c.get("outputs") and c.get("execution_count") is None for c in code_cells), \
        f"{path.name} is committed with outputs; clear them"
    assert "JAXQNAV_NOTEBOOK_QUICK" in code_cells[0].source, "the first code cell must hold the toy-size switch"
    # real sizes unless the switch says otherwise: only the tests set the toy size
    assert 'os.environ.get("JAXQNAV_NOTEBOOK_QUICK", "0") == "1"' in code_cells[0].source, \
        f"{path.name}: the first code cell must default to the real sizes"
    monkeypatch.setenv("JAXQNAV_NOTEBOOK_QUICK", "1")
    monkeypatch.delenv("JAXQNAV_SWEEP", raising=False)
    limit = TIMEOUT_S.get(path.name, 120)
    client = nbclient.NotebookClient(nb, timeout=limit, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    if path.name == "02_sweep_analysis.ipynb":
        # a sweep with other settings already in the notebook's folder (an earlier run's, say):
        # the notebook must not analyse it, but replace it with its own
        import jaxqnav as jq

        env, params = jq.make("TeleportGrid-10x10")
        jq.sweep(env, params, grid={"alpha": [0.5]}, num_seeds=2, num_episodes=3, hp=jq.HParams(max_steps=5),
                 out=str(tmp_path / "results" / "notebook02-quick"), progress=False)
    before = sorted(p.name for p in path.parent.iterdir())
    client.execute()  # the timeout is per cell: a guard against a hang, not a speed test
    errors = [o for c in code_cells for o in c.outputs if o.output_type == "error"]
    assert not errors, errors
    # files go under results/, never beside the notebooks
    assert sorted(p.name for p in path.parent.iterdir()) == before
    if path.name == "02_sweep_analysis.ipynb":
        import json

        manifest = json.loads((tmp_path / "results" / "notebook02-quick" / "sweep.json").read_text())
        assert (manifest["num_seeds"], manifest["num_episodes"]) == (8, 60)  # its own settings, not the stale ones
        assert manifest["grid_names"] == ["alpha", "gamma", "epsilon"]
    # no deprecated call (its warning would show on stderr)
    warned = [o.get("text", "") for c in code_cells for o in c.outputs
              if o.output_type == "stream" and "deprecat" in o.get("text", "").lower()]
    assert not warned, warned
    images = sum("image/png" in o.get("data", {}) for c in code_cells for o in c.outputs)
    assert images >= 2, f"{path.name} showed {images} figures"
