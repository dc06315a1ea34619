site_name: cil_torchrl
site_description: Causal imitation learning under unobserved confounding, TorchRL-native.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - search.suggest
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}
hooks:
  - docs/_hooks.py
exclude_docs: |
  _hooks.py
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
      # GitHub's anchors keep non-ASCII letters (#2-single-step-π-backdoor); so do ours
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            heading_level: 2
            # the house writes related parameters as one entry ("epochs, lr, patience: ...")
            # and lets the signature carry the types; griffe would warn on both
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Tutorials:
      - Quickstart: tutorials/quickstart.md
      - Bring your own diagram: tutorials/own_diagram.md
      - Bounds when nothing is imitable: tutorials/bounds.md
  - Guides:
      - Environments: environments.md
      - Identification: identify.md
      - The π-backdoor criterion, by example: pi-backdoor.md
      - Torch traffic backend: torch_backend.md
      - Gymnasium, SB3, Minari: interop.md
      - Migrating from CausalGym: migrating_from_causalgym.md
      - Sweeps on Ray: sweeps.md
      - The benchmark and its leaderboard: benchmark.md
      - Bounds when nothing is imitable: bounds.md
      - DAgger, interaction vs confounding: dagger.md
      - Results: results.md
      - Architecture: architecture.md
  - Reference notes:
      - Reference environments: reference-environments.md
      - Reference imitation: reference-imitation.md
  - API reference:
      - cil_torchrl.identify: api/identify.md
      - cil_torchrl.envs: api/envs.md
      - cil_torchrl.transforms: api/transforms.md
      - cil_torchrl.data: api/data.md
      - cil_torchrl.policies: api/policies.md
      - cil_torchrl.bounds: api/bounds.md
      - cil_torchrl.baselines: api/baselines.md
      - cil_torchrl.evaluation: api/evaluation.md
      - cil_torchrl.pipeline: api/pipeline.md
      - cil_torchrl.benchmark: api/benchmark.md
      - cil_torchrl.interop: api/interop.md
