# The documentation site: `make docs` builds it into site/ (tests/test_docs.py builds it in CI,
# strict: a warning fails the build).
site_name: Ablation toolkit
site_description: Semi-automated, image-guided robotic ablation of brain-tumor residues (RAVEN II, SFE)
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - mdx_truly_sane_lists:       # the pages are also read on GitHub, where a nested list is indented by 2
      nested_indent: 2
      truly_sane: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: false
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Architecture: architecture.md
  - The phantom and the geometry core: phantom.md
  - The behavior tree: behavior-tree.md
  - Ablation path planning: planning.md
  - The simulated bench: bench.md
  - Vision-guided execution: execution.md
  - The whole procedure: procedure.md
  - Driving a real RAVEN II: cell.md
  - Monte-Carlo trials: trials.md
  - Benchmarks: benchmarks.md
  - Your own images and cameras: own-images.md
  - SFE imaging and segmentation: imaging.md
  - 3D reconstruction and localization: reconstruction.md
  - API reference:
      - api/index.md
      - toolkit.geometry: api/geometry.md
      - toolkit.tool: api/tool.md
      - toolkit.zones: api/zones.md
      - toolkit.decision: api/decision.md
      - toolkit.phantom: api/phantom.md
      - toolkit.shapes: api/shapes.md
      - toolkit.residue: api/residue.md
      - toolkit.frames: api/frames.md
      - toolkit.adapter: api/adapter.md
      - toolkit.planning: api/planning.md
      - toolkit.imaging: api/imaging.md
      - toolkit.reconstruction: api/reconstruction.md
      - toolkit.bt: api/bt.md
      - toolkit.robot: api/robot.md
      - toolkit.control: api/control.md
      - toolkit.sensors: api/sensors.md
      - toolkit.procedure: api/procedure.md
      - toolkit.cell: api/cell.md
      - toolkit.evaluation: api/evaluation.md
      - toolkit.sim: api/sim.md
      - toolkit.bench: api/bench.md
      - toolkit.trials: api/trials.md
      - toolkit.viz: api/viz.md
