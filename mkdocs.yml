site_name: bbhgg
site_description: Bbox-HGG as TorchRL components
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
nav:
  - Home: index.md
  - Design: design.md
  - Tasks: tasks.md
  - Perception: perception.md
  - Transforms: transforms.md
  - Cluster: cluster.md
  - Results: results.md
  - Learner A/Bs: learner-ab.md
  - Development results: development.md
  - Trained agents: agents.md
  - Benchmarks: benchmarks.md
  - API:
      - bbhgg.envs: api/envs.md
      - bbhgg.transforms: api/transforms.md
      - bbhgg.replay: api/replay.md
      - bbhgg.hgg: api/hgg.md
      - bbhgg.graph: api/graph.md
      - bbhgg.perception: api/perception.md
      - bbhgg.pipeline: api/pipeline.md
      - bbhgg.modules: api/modules.md
      - bbhgg.objectives: api/objectives.md
      - bbhgg.train: api/train.md
markdown_extensions:
  - admonition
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
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            members_order: source
            show_submodules: false
            filters: ["!^_"]
validation:
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
