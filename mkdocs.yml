# The documentation site: `make docs` (mkdocs build --strict) runs in `make test`; a
# broken link, a page missing from the nav or a missing include fails it.
site_name: parnav
site_description: >-
  A MAVLink companion app for drones: 3-D parallel-navigation interception, an FCL
  obstacle map, target covariance and a SITL harness.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

plugins:
  - search

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      # includes are read from the repository root (make docs runs there); a missing
      # file is an error, not an empty include
      base_path: ["."]
      check_paths: true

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
  - Design:
      - Architecture: architecture.md
      - Departures from the paper: departures.md
      - Estimation and uncertainty: estimation.md
      - Obstacles: obstacles.md
      - Global planning: planning.md
      - Safety and failsafes: safety.md
      - Campaigns: campaigns.md
      - Examples: examples.md
  - Benchmarks: benchmarks.md
  - Specification:
      - Command line: spec/cli.md
      - Mission format: spec/mission-format.md
      - Guidance math (corrected): spec/guidance-math.md
      - MAVLink notes: spec/mavlink-notes.md
      - Style anchors: spec/style-anchors.md
      - JSON schemas: spec/schemas.md
      - Glossary: glossary.md
