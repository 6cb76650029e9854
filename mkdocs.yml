# The documentation site: the guides in docs/ and the API reference generated from the
# docstrings (docs/api/). `mkdocs build --strict` fails on a broken reference or link; the test
# suite runs it (tests/test_api_reference.py). `mkdocs serve` to read it locally.
site_name: stcmot
site_description: Spatio-temporal cohesion multiple object tracking for UAV video
repo_url: https://github.com/stcmot/stcmot
docs_dir: docs
theme:
  name: readthedocs
nav:
  - Home: index.md
  - Guides:
      - Architecture: architecture.md
      - Recipes: recipes.md
      - Plugins: plugins.md
      - Data: data.md
      - Synthetic data: synthetic.md
      - Augmentation and targets: augmentation.md
      - Backbones: backbones.md
      - Paper and official variants: variants.md
      - Training: training.md
      - Research workflow: research.md
      - Trackers: trackers.md
      - Evaluation: evaluation.md
      - Deployment: deployment.md
      - Export: export.md
      - CLI: cli.md
      - Troubleshooting: troubleshooting.md
  - Results:
      - Benchmarks: benchmarks.md
      - Ablation: ablation.md
  - API reference:
      - Overview: api/index.md
      - stcmot: api/stcmot.md
      - Models and heads: api/models.md
      - Data: api/data.md
      - Tracking: api/tracking.md
      - Evaluation: api/evaluation.md
      - Files: api/files.md
exclude_docs: |
  make_figure.py
  hooks.py
hooks:
  - docs/hooks.py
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
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            docstring_options:
              warn_missing_types: false  # the types are in the signatures
markdown_extensions:
  - tables
  - toc:
      permalink: true
      # GitHub's heading anchors, so that one link works on GitHub and on the site
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
