site_name: tsymp
site_description: Multi-drone path planning with TSympOCNet (JAX) and a PettingZoo drone-swarm environment
docs_dir: docs
site_dir: site
theme:
  name: readthedocs
  navigation_depth: 3

nav:
  - Home: index.md
  - Guide:
      - Environment: environment.md
      - Planner (TSympOCNet): planner.md
      - Scale and the IPOPT baseline: scale.md
      - IPOPT baseline in detail: collocation.md
      - Flying a plan (policies): policies.md
      - Reinforcement learning: rl.md
      - Reproducing the paper: reproduction.md
  - API reference:
      - tsymp_env: api/tsymp_env.md
      - planners.pipeline, registry, plan: api/pipeline.md
      - planners.tsympocnet: api/tsympocnet.md
      - planners.baselines: api/baselines.md
      - planners.guesses: api/guesses.md
      - planners.validation: api/validation.md
      - planners.policies: api/policies.md
      - planners.evaluation: api/evaluation.md
      - planners.rl: api/rl.md

markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_if_no_docstring: false
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            heading_level: 2
            filters: ["!^_"]

validation:
  links:
    anchors: warn
