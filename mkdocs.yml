site_name: crossdomain
site_description: Label 3D point clouds from 2D images
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
hooks:
  - tools/mkdocs_api.py
plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            merge_init_into_class: true
            show_if_no_docstring: false
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: warn
nav:
  - Home: index.md
  - User guide:
      - The demo: demo.md
      - Label transfer: transfer.md
      - Segmenters: segmenters.md
      - 3D refinement: refine.md
      - Survey scale: scale.md
      - The run report: report.md
      - RGB-D and depth cameras: rgbd.md
      - Lane markings: lanes.md
      - Incremental instances: incremental.md
      - 3D networks: learn3d.md
      - Calibration: calibration.md
      - Files: io.md
      - Cameras and poses: geometry-cameras.md
      - Z-buffer and visibility: geometry-zbuffer.md
      - "Notebook: the bridge workflow": notebooks/bridge_workflow.ipynb
      - Performance: performance.md
  - API reference:
      - crossdomain: api/crossdomain.md
      - core: api/core.md
      - geometry: api/geometry.md
      - io: api/io.md
      - segmenters: api/segmenters.md
      - transfer: api/transfer.md
      - refine: api/refine.md
      - metrics: api/metrics.md
      - synthetic: api/synthetic.md
      - learn3d: api/learn3d.md
      - pipelines: api/pipelines.md
      - report: api/report.md
      - parallel: api/parallel.md
      - calibration: api/calibration.md
