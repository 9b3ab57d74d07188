site_name: anyimagenav
site_description: Precise, last-meter image-goal navigation
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _hooks/
hooks:
  - docs/_hooks/sphinx_roles.py
theme:
  name: mkdocs
  navigation_depth: 3
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Conventions: conventions.md
  - Architecture: architecture.md
  - Components:
      - Occupancy and frontiers: components/occupancy_and_frontiers.md
      - Relevance map (Eq. 1-4): components/relevance_map.md
      - Frontier scorer (Eq. 5): components/frontier_scorer.md
      - Safe FMM planner (Eq. 6): components/safe_fmm_planner.md
      - Geometry verifier (Eq. 7-8): components/geometry_verifier.md
      - Keyframes and localizer: components/keyframes_and_localizer.md
      - Sim(3) aligner (Eq. 9): components/sim3_aligner.md
      - Pose refiner (Eq. 10): components/pose_refiner.md
      - Navigation components: components/navigation.md
      - The reference agent: components/agent.md
  - Backends: backends.md
  - Simulator and real meshes: simulator.md
  - Evaluation and the CLI: evaluation.md
  - Results: results.md
  - Performance: performance.md
  - Paper vs here: paper_vs_here.md
  - Troubleshooting: troubleshooting.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 3
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true
            filters: ["!^_"]
