# The documentation site: `mkdocs build --strict` (tests/test_docs.py builds it and opens it in headless Chromium).
# `mkdocs serve` previews it. The pages are the Markdown files under docs/; docs/blocks.md is generated
# (python -m sim.docgen blocks > docs/blocks.md) and docs/api.md is filled in from the docstrings by mkdocstrings.
site_name: graspsim
site_description: A discrete-time block-diagram simulator of the stable grasp of an under-actuated hand
docs_dir: docs
strict: true
use_directory_urls: false       # page.html, so the built site opens from the file system too

validation:                     # every one a warning, so the strict build fails on it
  omitted_files: info           # a page outside the nav is still built (and linked from the others)
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn

exclude_docs: |
  img/make_pictures.sh

theme:
  name: material
  font: false                   # no web fonts: the site needs no network
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences

hooks:
  - sim/docgen.py               # on_page_markdown: a link to ../README.md goes to the site's home

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              # the docstrings' reStructuredText habits as Markdown; a docstring warning fails the build only in
              # the modules listed (the others are written for `graspsim blocks` and help(), not for griffe)
              - sim.docgen:RstDocstrings:
                  strict: [sim.results, sim.diagram, sim.montecarlo, sim.graph, sim.pydata]
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3
            merge_init_into_class: true

nav:
  - Home: index.md
  - Manual:
      - Workflows: workflows.md
      - Command line: cli.md
      - "Reference: files, results, blocks": reference.md
      - Blocks reference: blocks.md
      - API reference: api.md
      - Design, benchmarks and tests: design.md
  - The method:
      - Contact detection, PID, engine: method.md
      - Force estimation: force.md
      - The stable grasp: grasp.md
      - "The grasp envelope: which objects hold": envelope.md
      - The hand plant: model.md
      - Tuning: tuning.md
      - Response checks: checks.md
  - Guides:
      - Python: guide/python.md
      - Run folders: guide/results.md
      - Response checks and sweeps: guide/checks.md
      - Monte Carlo ensembles: guide/montecarlo.md
      - Contact detection: guide/contact.md
      - Force estimation: guide/force.md
      - The stable grasp: guide/grasp.md
      - The hand plant: guide/hand.md
      - Gain tuning: guide/tune.md
      - Drawing a diagram: guide/graph.md
      - Seeing a grasp: guide/viz.md
      - Robustness: guide/robustness.md
