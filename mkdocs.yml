site_name: jaxqnav
site_description: Tabular Q-learning robot-navigation agents by the thousand in one JAX batch on a CPU
docs_dir: docs
# strict: a broken link between pages or to a figure fails the build (tests/test_docs_site.py)
strict: true
nav:
  - Home: index.md
  - User guide: guide.md
  - Performance: performance.md
  - Seed studies:
      - Overview: seed-studies.md
      - Seed 000 (point robot): seed-000.md
      - Seed 001 (LIDAR): seed-001.md
      - Seed 002 (shortest path): seed-002.md
      - Seed 003 (jumping obstacles): seed-003.md
      - Seed 004 (street graph): seed-004.md
  - Departures from the papers: departures.md
  - Bad input: bad-input.md
  - API reference: api.md
theme:
  name: material
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            heading_level: 3
markdown_extensions:
  - tables
  - toc:
      permalink: true
