# pre-commit hooks: `pip install pre-commit && pre-commit install` once per clone.
# The ruff version matches the one pinned in pyproject's test extra (what .ci/run uses);
# the rules and exceptions are in pyproject.toml ([tool.ruff]).
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff-check
        args: [--fix]
      - id: ruff-format
