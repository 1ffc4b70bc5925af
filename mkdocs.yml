site_name: fabricfit
site_description: Stress response of 2D granular packings from their contact fabric, forward and inverse, in JAX
docs_dir: docs
strict: true
exclude_docs: |
  hooks/
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocs-jupyter:
      # stored notebooks carry no outputs; FABRICFIT_DOCS_EXECUTE=true runs them at build time (~6 min on 2 cores)
      execute: !ENV [FABRICFIT_DOCS_EXECUTE, false]
      allow_errors: false
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          options:
            extensions:
              - docs/hooks/roles.py:SphinxRoles  # :func:`x` -> `x` on the site
            docstring_style: numpy
            docstring_section_style: list  # a grouped entry ("n_k, tail : int, float") shows no misread default
            show_source: false
            show_root_heading: false
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: true
            heading_level: 2
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - tutorials.md
      - notebooks/01_fabric_to_response.ipynb
      - notebooks/02_fit_depth_profiles.ipynb
      - notebooks/03_sensitivity_and_identifiability.ipynb
      - notebooks/04_speed_vs_accuracy.ipynb
      - notebooks/05_low_friction_and_rays.ipynb
      - notebooks/06_joint_fits_and_design.ipynb
      - notebooks/07_posterior.ipynb
      - notebooks/08_from_contacts.ipynb
  - Guides:
      - Scenes: scenes.md
      - Families and nuisances: families.md
      - Data format: data-format.md
      - How a fit works: fitting.md
      - Measurements and contacts: measurements.md
      - Joint fits and consistency: joint-fits.md
      - Experiment design: experiment-design.md
      - Posterior sampling: posterior.md
      - Accuracy and speed: accuracy.md
  - Reference:
      - Conventions: conventions.md
      - Bad input: bad-input.md
      - Library map: library.md
      - API:
          - fabricfit: api/fabricfit.md
          - fabricfit.fabric: api/fabric.md
          - fabricfit.response: api/response.md
          - fabricfit.inverse: api/inverse.md
          - fabricfit.planning: api/planning.md
          - fabricfit.io: api/io.md
  - Validation:
      - validation.md
      - Discrete packings: discreteness.md
  - Performance: performance.md
  - Limitations: limitations.md
  - Design: design.md
  - Citing: citing.md
