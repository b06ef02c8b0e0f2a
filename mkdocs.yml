# The documentation: docs/*.md, built by `make test` (mkdocs build --strict: a warning, such as a
# link to a page or file that does not exist, fails it) into build/docs (ignored, with build/).
# docs/results is a link to results/, so pages link and show the results files themselves.
site_name: cdpr_ros
site_description: ROS 2 Jazzy control stack for a 4-cable cable-driven parallel robot
docs_dir: docs
site_dir: build/docs
strict: true
use_directory_urls: false
theme:
  name: mkdocs
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Set-up: setup.md
  - Plants: plants.md
  - Topics, nodes and parameters: contract.md
  - The demo: demo.md
  - Code map: code-map.md
  - Training: training.md
  - Results: results.md
  - Speed: speed.md
  - Bags: bags.md
not_in_nav: |
  /results/
