# The same lint, format and type checks as CI (`./hl test` runs them before the suite), from the
# project's own locked environment, so a commit is checked by exactly the versions CI uses:
#   .venv/bin/pip install pre-commit   (or: uv tool install pre-commit)
#   pre-commit install                 (then each `git commit` runs these)
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check (as ./hl test)
        entry: .tools/bin/uv run --locked --no-sync ruff check hapticlog policies plugins tests scripts
        language: system
        pass_filenames: false
        types: [python]
      - id: ruff-format
        name: ruff format --check (as ./hl test)
        entry: .tools/bin/uv run --locked --no-sync ruff format --check hapticlog policies plugins tests scripts
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy
        name: mypy (as ./hl test; paths from [tool.mypy] in pyproject.toml)
        entry: .tools/bin/uv run --locked --no-sync mypy
        language: system
        pass_filenames: false
        types: [python]
