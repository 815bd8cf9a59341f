# pre-commit (https://pre-commit.com): `pre-commit install` once, then ruff checks the staged
# Python files at every commit. The hooks run the tools of the virtual environment the project
# is installed in (pip install -e '.[test]'), so their versions and settings are the project's
# own (pyproject.toml) and no hook is downloaded. The tree is not ruff-format formatted, so
# there is no format hook. mypy takes ~15 s on the whole tree: `pre-commit run mypy
# --hook-stage manual --all-files`, or let CI (.ci/run) run it.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: mypy
        name: mypy (the packages of [tool.mypy] in pyproject.toml)
        entry: mypy
        language: system
        pass_filenames: false
        always_run: true
        stages: [manual]
