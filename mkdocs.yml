site_name: dropdagger
site_description: Safe interactive imitation learning - DropoutDAgger and its baselines on dm_control tasks
docs_dir: docs
strict: true
exclude_docs: |
  results/**/report.md
  notebooks/__init__.py
theme:
  name: material
  font: false  # the system's fonts: the site loads nothing from the network (MathJax is served from it too)
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Installation: installation.md
  - Concepts: concepts.md
  - Tasks: tasks.md
  - Experts: experts.md
  - Reproduction: reproduction.md
  - Beyond the paper: beyond.md
  - Benchmarks: benchmarks.md
  - Every gate and its burden: gates.md
  - Results you can trust: trust.md
  - For teaching: teaching.md
  - Specification: specification.md
  - Architecture: architecture.md
  - Tutorials:
      - The tasks: notebooks/01_tasks.ipynb
      - Uncertainty from dropout: notebooks/02_dropout_uncertainty.ipynb
      - DAgger on the Dubins room: notebooks/03_dubins_dagger.ipynb
      - HalfCheetah: notebooks/04_half_cheetah.ipynb
      - Sensitivity to tau, p and d: notebooks/05_sensitivity.ipynb
      - "For a course: your own rule and task": notebooks/06_course_exercises.ipynb
      - You are the expert: notebooks/07_you_are_the_expert.ipynb
      - "From imitation: a gymnasium task, an SB3 expert": notebooks/08_gymnasium_bridge.ipynb
  - API reference:
      - dropdagger.tasks: api/tasks.md
      - dropdagger.rules: api/rules.md
      - dropdagger.novice: api/novice.md
      - "dagger, rollout, environments, runs": api/dagger.md
      - dropdagger.experts: api/experts.md
      - "presets, experiments, claims": api/experiments.md
      - "plotting, curves, report, tradeoff, drawing": api/plotting.md
      - "train_expert, gym_adapter, bridge": api/training.md
      - dropdagger.teaching.tutorial: api/tutorial.md
plugins:
  - search
  - mkdocs-jupyter:
      execute: !ENV [DOCS_EXECUTE, false]
      include_source: true  # the download is the students' copy (hooks below), without solutions
      remove_tag_config:  # exercises' solutions and their discussion stay out of the site (the notebooks keep them)
        remove_cell_tags: [solution, teacher]
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            docstring_style: google
            merge_init_into_class: true
            show_root_heading: true
# Hooks: every notebook page, and its download, is the students' copy (scripts/student_notebooks.py);
# MathJax is served from the site itself (scripts/mkdocs_offline_math.py copies it in from the docs
# extra's django-static-mathjax), so formulas render offline.
hooks:
  - scripts/site_student_copies.py
  - scripts/mkdocs_offline_math.py
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.snippets:  # the report tables are included from docs/results/*/report.md
      base_path: [docs]
      check_paths: true
extra_javascript:
  - javascripts/mathjax-config.js
  - javascripts/mathjax/tex-mml-chtml.js
