site_name: taichidem
site_description: Discrete element method for powder spreading in powder-bed additive manufacturing, on Taichi
docs_dir: docs
site_dir: build/site            # build/ is ignored by git
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - Quick start: quickstart.md
  - User guide:
      - Scenes, materials, particles: guide/scenes.md
      - Contact models: guide/contact-models.md
      - Walls and motion: guide/walls.md
      - Spreading studies: guide/studies.md
      - Bed metrics: guide/metrics.md
      - Output files and checkpoints: guide/io.md
      - Viewer: guide/viewer.md
      - Command line and TOML studies: guide/cli.md
      - Run-file reliability: reliability.md
  - Gallery:
      - Overview: gallery.md
      - "Seed 000: packed beds, four passes": gallery/seed000_passes.md
      - "Seed 001: blade + JKR": gallery/seed001_blade.md
      - "Seed 002: roller + JKR": gallery/seed002_roller.md
      - "Seed 003: blade, adhesion, rough plates": gallery/seed003_blade_adhesion.md
      - "Seed 004: moisture and shield gas": gallery/seed004_moisture.md
  - API reference:
      - taichidem: api/core.md
      - taichidem.models: api/models.md
      - taichidem.geometry: api/geometry.md
      - taichidem.psd and insertion: api/psd-insertion.md
      - taichidem.spreading and sleep: api/spreading.md
      - taichidem.metrics: api/metrics.md
      - taichidem.io: api/io.md
      - taichidem.app: api/app.md
  - References: references.md

exclude_docs: |
  make_screenshots.py
  make_viewer_screenshots.py
  _hooks/

hooks:
  - docs/_hooks/toml_keys.py
  - docs/_hooks/repo_links.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            # the docstrings are rendered as Markdown after docs/_hooks/griffe_units.py has rewritten
            # their numpy-like sections, Sphinx roles and literal blocks (see that file)
            docstring_style: null
            extensions:
              - docs/_hooks/griffe_units.py:UnitBrackets
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
            heading_level: 2
            show_if_no_docstring: false
