# The documentation site: `make docs` builds it strictly into site/ (no network needed).
site_name: hrc-replay
site_description: Offline log replay and evaluation workbench for human-robot collaboration research
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false                # no Google Fonts: the site reads offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null      # our docstrings are prose with ``code``; no section parsing
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            heading_level: 2
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            show_if_no_docstring: false
            filters: ["!^_"]

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Commands: commands.md
  - Reading logs: reading-logs.md
  - Replay and closed loop: replay.md
  - Metrics and statistics: metrics-and-statistics.md
  - Labelling: labelling.md
  - Study files: study-files.md
  - Studies:
      - Reaching (baselines): studies/reaching.md
      - Co-manipulation: studies/comanipulation.md
      - Pick-and-place (DNF): studies/pick-and-place.md
      - Assembly: studies/assembly.md
      - Co-transport (ACT, AFC): studies/cotransport.md
  - Extending: extending.md
  - Benchmarks: benchmarks.md
  - Testing: testing.md
  - Architecture: architecture.md
  - API:
      - replay.log: api/log.md
      - replay.readers: api/readers.md
      - replay.prepare: api/prepare.md
      - replay.pipelines.base: api/pipelines-base.md
      - replay.pipelines.registry: api/pipelines-registry.md
      - replay.scenarios: api/scenarios.md
      - replay.partner_fit: api/partner-fit.md
      - replay.handover: api/handover.md
      - replay.fidelity: api/fidelity.md
      - replay.engine: api/engine.md
      - replay.run: api/run.md
      - replay.batch: api/batch.md
      - replay.study: api/study.md
      - replay.metrics.registry: api/metrics-registry.md
      - replay.plugins: api/plugins.md
      - replay.labeling.schema: api/labeling-schema.md
      - replay.viz: api/viz.md
      - replay.bench: api/bench.md
      - replay.report.compare: api/report-compare.md
