# Documentation site: `pip install -e ".[docs]"`, then `mkdocs serve` (live) or `mkdocs build --strict` (into site/).
# The environment pages and the benchmark write-ups are generated at build time by docs/hooks.py.
site_name: tensegrity-gym
site_description: Gymnasium MuJoCo environments, model-based experts and learning baselines for cable-driven tensegrity robots
copyright: MIT licence. Models and controllers after B. Cera, UC Berkeley PhD thesis, 2020.
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - navigation.footer
    - toc.follow
    - search.highlight
    - search.suggest
    - content.code.copy
    - content.tabs.link
  palette:
    - media: "(prefers-color-scheme: light)"
      scheme: default
      primary: deep purple
      toggle: {icon: material/brightness-7, name: Dark mode}
    - media: "(prefers-color-scheme: dark)"
      scheme: slate
      primary: deep purple
      toggle: {icon: material/brightness-4, name: Light mode}

hooks:
  - docs/hooks.py

exclude_docs: |
  *.py
  __pycache__/

validation:
  links:
    anchors: warn  # a link to a missing heading fails the strict build too

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/griffe_roles.py:SphinxRoles
            docstring_style: google
            docstring_options:  # the code documents "a, b: meaning" together and types in the signatures
              warn_unknown_params: false
              warn_missing_types: false
            filters: public
            members_order: source
            heading_level: 3
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: false  # the types are in the parameter tables
            separate_signature: true
            merge_init_into_class: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.tabbed:
      alternate_style: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environments: envs/index.md  # docs/hooks.py adds one page per registered id
  - Experts: experts.md
  - State estimation: estimation.md
  - Datasets: datasets.md
  - Training: training.md
  - Benchmarks: benchmarks.md  # docs/hooks.py adds the write-ups of benchmarks/*.md
  - API reference: api.md
