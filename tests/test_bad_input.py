"""The bad-input table of docs/bad-input.md: every row is refused as it says (exit 2, one line
containing its message, nothing written)."""

import re
import shlex
from pathlib import Path

import pytest

from jaxqnav.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "bad-input.md"
FILES = {"room.txt": "S....\n.....\n....G\n", "badchar.txt": "S..X\n...G\n", "twos.txt": "S..S\n...G\n",
         "syntax.toml": "alpha = [0.1\n", "unknown.toml": "colour = 1\n", "quoted.toml": 'alpha = ["0.1"]\n',
         "seeds.toml": 'seeds = "4"\n'}


def table_rows(text: str) -> list[tuple[str, str]]:
    rows = []
    for line in text.splitlines():
        m = re.fullmatch(r"\| \d+ \| `jaxqnav (.+?)` \| `(.+)` \|", line)
        if m:
            rows.append((m.group(1), m.group(2).replace("\\|", "|")))
    return rows


ROWS = table_rows(PAGE.read_text())


def test_the_table_has_forty_rows_or_more():
    assert len(ROWS) >= 40
    assert len({cmd for cmd, _ in ROWS}) == len(ROWS)  # no row twice


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    path = tmp_path_factory.mktemp("bad-input")
    for name, text in FILES.items():
        (path / name).write_text(text)
    import os

    cwd = os.getcwd()
    os.chdir(path)
    try:
        assert main(["sweep", "--preset", "smoke", "--out", "run", "-q"]) == 0
    finally:
        os.chdir(cwd)
    return path


def _snapshot(path: Path) -> dict:
    return {str(p.relative_to(path)): p.stat().st_mtime_ns for p in sorted(path.rglob("*"))}


@pytest.mark.parametrize("command, message", ROWS, ids=[c for c, _ in ROWS])
def test_each_bad_input_is_refused_as_the_table_says(command, message, folder, monkeypatch, capsys):
    monkeypatch.chdir(folder)
    before = _snapshot(folder)
    args = shlex.split(command)
    try:
        status = main(args)
    except SystemExit as stop:  # argparse's own refusals
        status = stop.code
    err = capsys.readouterr().err.strip()
    assert status == 2, err
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"jaxqnav {args[0]}: error: "), err
    pos = 0
    for part in message.split(" ... "):
        part = part.strip().rstrip(".").rstrip()
        found = err.find(part.rstrip("..."), pos)
        assert found >= 0, f"{part!r} not in {err!r}"
        pos = found + len(part.rstrip("..."))
    assert _snapshot(folder) == before, "a refused command wrote something"
