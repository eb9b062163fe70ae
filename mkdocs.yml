site_name: jaxqnav
site_description: Tabular Q-learning robot-navigation agents by the thousand in one JAX batch on a CPU
docs_dir: docs
# strict: a broken link between pages or to a figure fails the build (tests/test_docs_site.py)
strict: true
nav:
  - Home: index.md
  - User guide: guide.md
  - Performance: performance.md
  - Seed studies: seed-studies.md
  - Departures from the papers: departures.md
  - Bad input: bad-input.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
