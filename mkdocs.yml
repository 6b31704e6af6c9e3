site_name: odv-ilc
site_description: Learning to tune iterative learning control (LSI²-ILC) on a six-wheeled omni-directional vehicle
repo_url: https://github.com/odv-ilc/odv-ilc
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_root_heading: true
            show_source: false
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
nav:
  - Home: index.md
  - Guides:
      - The paper reproduction: reproduction.md
      - The vehicle model: model.md
      - Z-commands: zcommands.md
      - Gymnasium environments: environments.md
      - The ILC library: ilc.md
      - Tuning an ILC on your own plant: trial_to_trial.md
      - Learned tuning and the benchmark: tuning.md
      - Sweeps on Ray: sweeps.md
      - Speed: speed.md
      - Tests: tests.md
  - Architecture: architecture.md
  - Results:
      - Reproduction (generated): figures/reproduce.md
      - Benchmark protocol v2: benchmark/protocol.md
      - Benchmark (generated): benchmark/benchmark.md
      - Calibration (generated): calibration/calibration.md
      - Sensitivity (generated): sensitivity/sensitivity.md
  - API reference:
      - ilc: api/ilc.md
      - odv_env: api/odv_env.md
      - baselines: api/baselines.md
  - Changelog: changelog.md
