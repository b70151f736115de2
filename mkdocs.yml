# The user guide: `mkdocs build --strict` (in `make test`: a broken link, a missing page or a bad docstring
# reference fails it), `mkdocs serve` to read it locally. Pages in docs/; docs/reference/ is generated
# (`python docs/generate.py`), the benchmark and campaign tables are rendered (`python benchmarks/render.py`).
site_name: absorber_ros
site_description: A ROS 2 node suite that emulates a semi-active pneumatic shock absorber and runs Identification-based Predictive Control on it
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  *.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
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
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            docstring_style: sphinx
            heading_level: 3
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Scenarios: scenarios.md
  - Controllers: controllers.md
  - ROS 2: ros.md
  - Recordings and analysis: recordings.md
  - Campaigns: campaigns.md
  - Python API: api.md
  - Benchmarks: benchmarks.md
  - Troubleshooting: troubleshooting.md
  - Architecture:
      - Layers and the control step: architecture.md
      - Controllers on a realistic rig: control.md
  - Reference:
      - Command line: reference/cli.md
      - Topics: reference/topics.md
      - Parameters: reference/parameters.md
      - Services: reference/services.md
      - Lockstep protocol: reference/protocol.md
      - Run summary: reference/summary.md
      - Live view: reference/live.md
