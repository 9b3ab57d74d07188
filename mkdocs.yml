site_name: anyimagenav
site_description: Precise, last-meter image-goal navigation
docs_dir: docs
strict: true
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Conventions: conventions.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
