site_name: pcckit
site_description: Kinematics, mechanics and control of tendon-driven continuum robots (PCC), with generated C.
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Model files: model-files.md
  - Command line: cli.md
  - Python API: python-api.md
  - C API and firmware: c-api.md
  - Control and simulation: control.md
  - Estimation: estimation.md
  - Rod statics: statics.md
  - Calibration: calibration.md
  - Viewer and recording: viewer.md
  - ROS 2: ros2.md
  - Benchmarks: benchmarks.md
  - Experiments: experiments.md
  - Conventions: conventions.md
  - JSON results: json-schema.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            heading_level: 3
            docstring_style: google
            show_signature_annotations: true
            separate_signature: true
not_in_nav: |
  references/*
