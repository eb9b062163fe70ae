"""Every "chosen here" in the code cites a row of the departures table (docs/departures.md).

A value the papers do not give is chosen in the code and marked ``chosen here [002.2]`` (the
table's id: seed and row); the table in docs/departures.md holds one row per id
with the measured effect or why it was not measured. This test reads both, so that a new choice
cannot be added without its row and a row cannot be renumbered under the code.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ID = r"\d{3}\.\d+"
# "chosen here", the words possibly wrapped across lines of a docstring or of # comments
MARKER = re.compile(r"chosen(?:\s|#)+here(?:\s+\[(" + ID + r"(?:,(?:\s|#)*" + ID + r")*)\])?")


def table_ids(readme: str) -> list[str]:
    lines = readme.split("\n")
    head = next(i for i, line in enumerate(lines) if line.startswith("| id (seed.row) | the paper says |"))
    ids = []
    for line in lines[head + 2:]:
        if not line.startswith("| "):
            break
        ids.append(line.split("|")[1].strip())
    return ids


def code_markers(root: Path = ROOT) -> list[tuple[str, int, list[str]]]:
    """(file, line, cited ids) of every "chosen here" in jaxqnav/ and experiments/ (the words
    may wrap across a line; an uncited marker has no ids)."""
    found = []
    for folder in ("jaxqnav", "experiments"):
        for path in sorted((root / folder).rglob("*.py")):
            text = path.read_text()
            for m in MARKER.finditer(text):
                ids = [] if m.group(1) is None else [x.strip(" \n#") for x in m.group(1).split(",")]
                found.append((str(path.relative_to(root)), text.count("\n", 0, m.start()) + 1, ids))
    return found


def test_the_departures_table_has_unique_ids_in_order():
    ids = table_ids((ROOT / "docs" / "departures.md").read_text())
    assert len(ids) >= 40 and len(set(ids)) == len(ids)
    for seed in sorted({i.split(".")[0] for i in ids}):
        rows = [int(i.split(".")[1]) for i in ids if i.startswith(seed + ".")]
        assert rows == list(range(1, len(rows) + 1)), seed


def test_every_chosen_here_cites_a_row():
    ids = set(table_ids((ROOT / "docs" / "departures.md").read_text()))
    markers = code_markers()
    assert len(markers) >= 40  # the markers exist (the pattern finds them)
    uncited = [f"{f}:{n}" for f, n, cited in markers if not cited]
    assert not uncited, f"'chosen here' without a departures-table id: {uncited}"
    unknown = [f"{f}:{n} [{i}]" for f, n, cited in markers for i in cited if i not in ids]
    assert not unknown, f"ids that are not rows of the departures table: {unknown}"


def test_the_check_sees_a_new_uncited_choice(tmp_path):
    """The scan itself: a file with an uncited marker (wrapped across lines) and one citing an
    id are both found, with their lines and ids."""
    (tmp_path / "jaxqnav").mkdir()
    (tmp_path / "experiments").mkdir()
    (tmp_path / "jaxqnav" / "a.py").write_text("x = 1  # 0.3, chosen\n# here\ny = 2  # chosen here [004.9]\n")
    (tmp_path / "experiments" / "b.py").write_text('"""alpha (chosen here [000.2, 000.3])"""\n'
                                                   '# (chosen here [000.4,\n# 000.5])\n')
    assert code_markers(tmp_path) == [("jaxqnav/a.py", 1, []), ("jaxqnav/a.py", 3, ["004.9"]),
                                      ("experiments/b.py", 1, ["000.2", "000.3"]),
                                      ("experiments/b.py", 2, ["000.4", "000.5"])]
