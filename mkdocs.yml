# Documentation site: `pip install ".[docs]"`, then `mkdocs serve` (or `mkdocs build
# --strict`, which the test suite runs when mkdocs is installed).  Offline: the built-in
# theme, no plugins, no remote assets.
site_name: pebigrid
site_description: Unstructured PEBI (Voronoi) grids for reservoir and groundwater simulation
docs_dir: docs
site_dir: build/site
theme:
  name: mkdocs
  navigation_depth: 3
strict: true
use_directory_urls: false
exclude_docs: |
  build_api.py
  build_gallery.py
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Cell quality: cell-quality.md
  - Messy fault maps: robustness.md
  - Gallery: gallery.md
  - Case files: case-files.md
  - To a simulation: simulation.md
  - Ensembles: ensembles.md
  - From MRST upr: upr.md
  - API reference: api.md
  - Conventions: conventions.md
  - Contributing: contributing.md
