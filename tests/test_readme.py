"""The README's code blocks marked ``<!-- runs in tests/test_readme.py -->`` run as written.

Each marked ``python`` block is executed in a fresh namespace (so it must be self-contained:
its own imports), and the numbers its comments quote (``# V*(start) = 0.542``) are checked
where the test names them.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# the README and every page of the docs site
PAGES = [README] + sorted((ROOT / "docs").glob("*.md"))
MARK = "<!-- runs in tests/test_readme.py -->"
NOT_RUN = re.compile(r"<!-- not run: (.+?) -->")


def marked_blocks(text: str) -> list[str]:
    """The ``python`` blocks right after the marker line, in order."""
    return re.findall(re.escape(MARK) + r"\n```python\n(.*?)```", text, re.S)


def _all_blocks():
    return [(page.relative_to(ROOT).as_posix(), i, code) for page in PAGES
            for i, code in enumerate(marked_blocks(page.read_text()))]


def test_marked_blocks_exist():
    blocks = marked_blocks(README.read_text())
    assert blocks, "no README block is marked to run"
    for page in PAGES:
        text = page.read_text()
        # the marker sits right before a block: none is left dangling
        assert text.count(MARK) == len(marked_blocks(text)), page


def test_every_python_block_runs_or_says_why_not():
    for page in PAGES:
        text = page.read_text()
        for m in re.finditer(r"(?m)^```python\n", text):
            before = text[:m.start()].rstrip("\n").rsplit("\n", 1)[-1]
            assert before == MARK or NOT_RUN.fullmatch(before), (
                f"{page.name} line {text.count(chr(10), 0, m.start()) + 1}: a python block neither marked "
                f"'{MARK}' nor '<!-- not run: REASON -->'")


@pytest.mark.parametrize("page, index, code", _all_blocks(), ids=lambda v: v if isinstance(v, str) else None)
def test_marked_block_runs(page, index, code, tmp_path, monkeypatch):
    from jaxqnav.envs import registry

    if "gymnasium" in code:
        pytest.importorskip("gymnasium")
    monkeypatch.chdir(tmp_path)  # files a block writes land in a fresh folder
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))  # a block's register() stays here
    namespace: dict = {}
    exec(compile(code, f"{page} block {index}", "exec"), namespace)
    planning = namespace.get("planning")
    if "from_gymnasium" in code:  # FrozenLake through Gymnasium: the value jq.envs.frozen_lake() gives
        model = namespace["model"]
        assert round(float(namespace["jq"].planning.value_iteration(model, gamma=0.99).v[0]), 3) == 0.542
    if "export_policies" in code:
        assert (tmp_path / "policies.npz").exists() and (tmp_path / "logs" / "curves.csv").exists()
        assert namespace["policies"]["policy"].dims == ("alpha", "seed", "state")
    if "register(" in code:
        assert namespace["env"].name == "Corridor-v0" and namespace["env"].num_states == 36
    if "frozen_lake()" in code:  # the tabular block: the value its comment quotes
        assert round(float(planning.value_iteration(namespace["model"], gamma=0.99).v[0]), 3) == 0.542
    if "StaticGrid-20x20" in code:  # the planners' block: its shortest paths, 29.56 and 31.90
        omap = namespace["params"].obstacle_map
        assert round(planning.shortest_path(omap, (0, 1), (18, 19), 8).length, 2) == 29.56
        assert round(planning.shortest_path(omap, (0, 1), (18, 19), 8, corner_cutting=False).length, 2) == 31.90


@pytest.mark.slow
def test_the_floor_heatmap_numbers_the_guide_quotes(tmp_path):
    """The user guide quotes the floor map's heatmap (deterministic: fixed keys): learned 0.660,
    optimal 0.750 at T = 20, within 0.05 of optimal on 85 % of the 40 goal cells."""
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "jaxqnav.cli", "heatmap", "--map", str(ROOT / "docs" / "floor.txt"), "--max-steps",
           "20,50", "--seeds", "20", "--episodes", "300", "--trials", "200", "--out", str(tmp_path)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert "40 goal cells" in r.stdout
    assert "T=20: mean success random_fixed" in r.stdout and "learned 0.660, optimal 0.750" in r.stdout
    assert "within 0.05 of optimal on 85% of cells" in r.stdout
    guide = (ROOT / "docs" / "guide.md").read_text()
    assert "85 % of the 40 goal cells" in guide and "0.660, optimal 0.750" in guide
