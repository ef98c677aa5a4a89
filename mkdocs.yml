site_name: curvetrack
site_description: Multi-robot curve tracking with collision avoidance — vector fields, parameterized distributed MPC (ADMM) and cascaded quadrotor control
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _generated/
  _hooks/

theme:
  name: material
  font: false          # no web fonts: the site builds and reads offline
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-4, name: Light mode}

extra_css:
  - css/extra.css

hooks:
  - docs/_hooks/cli_reference.py

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: false
            separate_signature: true
            heading_level: 2
            extensions:
              - docs/_hooks/roles.py:SphinxRoles

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [docs/_generated]
      check_paths: true

nav:
  - Home: index.md
  - Tutorials:
      - First run: tutorials/first-run.md
      - Your own curve and scenario: tutorials/your-scenario.md
      - From Python: tutorials/python.md
      - Quadrotors on a moving curve: tutorials/quadrotors.md
  - How-to guides:
      - Run a Monte Carlo sweep: how-to/sweeps.md
      - Tune the MPC's weights: how-to/tune.md
      - Watch a run (report, video): how-to/watch.md
      - Add the safety filter: how-to/safety-filter.md
      - Put obstacles in the arena: how-to/obstacles.md
      - Drive robots in another simulator: how-to/host-loop.md
      - Lose messages, fail robots: how-to/lossy-network.md
      - One process per robot: how-to/swarm.md
      - Robots of another size or speed: how-to/other-robots.md
      - Reproduce the dissertation: how-to/reproduce.md
      - Measure speed: how-to/measure-speed.md
      - Add a θ strategy: how-to/new-strategy.md
  - Reference:
      - Command line: reference/command-line.md
      - Scenario files: reference/scenario-files.md
      - Outputs and metrics: reference/outputs.md
      - Limits and estimates: reference/limits.md
      - Python API:
          - The package: reference/api/index.md
          - Curves, fields, dynamics: reference/api/blocks.md
          - Controllers, MPC, ADMM: reference/api/control.md
          - The DMPC composed: reference/api/dmpc.md
          - Simulation: reference/api/sim.md
          - Scenarios, runs, results: reference/api/runs.md
          - Views and studies: reference/api/views.md
          - The swarm: reference/api/swarm.md
  - Explanation:
      - How curvetrack is built: explanation/design.md
      - Readings of the text: explanation/readings.md
      - Results beside the dissertation (Sec. 5.2): explanation/results-5-2.md
      - Results beside the dissertation (Sec. 5.1): explanation/results-5-1.md
      - Where we differ, and why: explanation/differences.md
      - The fidelity experiments: explanation/fidelity.md
      - When the MPC pays off: explanation/baselines.md
      - Why the DMPC was slow, and the tuned settings: explanation/dmpc-speed.md
      - The safety filter: explanation/safety.md
      - Obstacles: explanation/obstacles.md
      - Unicycles and fixed-wing aircraft: explanation/unicycles.md
      - Lost messages and failing robots: explanation/network.md
      - The swarm's design: explanation/swarm.md
      - Asynchronous ADMM: explanation/asynchronous.md
      - Speed: explanation/speed.md
      - How it is tested: explanation/testing.md
      - Not yet here: explanation/not-yet.md
