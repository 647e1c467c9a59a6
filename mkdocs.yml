# The documentation site: `mkdocs build --strict` (run by `make test`) checks every internal link and every docstring
# the API reference reads. `make docs` builds it into build/site; `mkdocs serve` previews it.
site_name: aam-mujoco
site_description: A MuJoCo eVTOL flight simulator with SIM communication, a digital twin and DQN field tuning
docs_dir: docs
site_dir: build/site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    - scheme: default

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            show_submodules: true
            show_source: false
            show_root_heading: false
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            separate_signature: true
            show_signature_annotations: true

nav:
  - Home: index.md
  - Guides:
      - Getting started: getting-started.md
      - The aam command: cli.md
      - Scenarios: scenarios.md
      - Physics and control: physics.md
      - Energy and turbulence: energy.md
      - The safety filter: safety.md
      - The air corridor: corridor.md
      - The potential field: fields.md
      - SIM communication: sim.md
      - The digital twin: twin.md
      - Metrics: metrics.md
      - RL libraries: rl.md
      - Batches and Ray: batch.md
      - Flight records: record.md
      - Videos: videos.md
      - The 3D viewer (Rerun): viewer.md
      - Figures: figures.md
      - Trained policies: policies.md
      - Results against the paper: results.md
  - Generated references:
      - Scenario keys: scenario-reference.md
      - The run JSON: run-json.md
  - API reference:
      - reference/index.md
      - scenario: reference/scenario.md
      - util: reference/util.md
      - guidance: reference/guidance.md
      - safety: reference/safety.md
      - comm: reference/comm.md
      - analysis: reference/analysis.md
      - physics: reference/physics.md
      - viz: reference/viz.md
      - flight: reference/flight.md
      - twin: reference/twin.md
      - learn: reference/learn.md
      - envs: reference/envs.md
      - batch: reference/batch.md
      - figures: reference/figures.md
      - cli: reference/cli.md
