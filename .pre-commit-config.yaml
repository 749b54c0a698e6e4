# The gate, as local hooks that run the tools installed in .venv (no hook is fetched from the network):
#   .venv/bin/pre-commit install        # once, then every commit runs them
#   .venv/bin/pre-commit run --all-files
repos:
  - repo: local
    hooks:
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --check
        language: system
        types: [python]
      - id: ruff
        name: ruff check (lint and the layers' banned imports)
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy (strict for alignment/ and robot/)
        entry: scripts/mypy-tree.sh
        language: system
        pass_filenames: false
        types: [python]
