"""The docs site (mkdocs.yml, docs/) builds with MkDocs (Material theme, the API reference by
mkdocstrings from the docstrings) in strict mode: every page in the nav, no broken link between
pages or to a figure, no docstring mkdocstrings cannot read."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_site_builds_strictly(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("material")
    pytest.importorskip("mkdocstrings_handlers.python")
    import os

    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300,
                       env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert r.returncode == 0, r.stdout + r.stderr
    for page in ("index.html", "guide/index.html", "performance/index.html", "seed-studies/index.html",
                 "departures/index.html", "bad-input/index.html", "api/index.html"):
        assert (tmp_path / "site" / page).exists(), page
    # the API reference is generated from the docstrings
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert "to_vector_env" in api and "Gymnasium's next-step autoreset" in api.replace("&#39;", "'")
    # every page of docs/ is in the nav (none left unreachable)
    nav = (ROOT / "mkdocs.yml").read_text()
    assert all(p.name in nav for p in (ROOT / "docs").glob("*.md"))
