"""The pre-commit hooks run the same checks as CI (`./hl test`), on the same paths."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_pre_commit_runs_the_ci_lint_format_and_type_checks_on_the_ci_paths():
    hl = (ROOT / "hl").read_text()
    lint_paths = shlex.split(re.search(r"^LINT_PATHS=\((.*?)\)", hl, re.M)[1])
    ci = {
        "ruff-check": ["ruff", "check", *lint_paths],
        "ruff-format": ["ruff", "format", "--check", *lint_paths],
        "mypy": ["mypy"],
    }
    for tool in ("ruff check", "ruff format --check", "mypy"):
        assert re.search(rf'"\$\{{RUN\[@\]\}}" {re.escape(tool)}', hl), tool  # still what ./hl test runs
    hooks = {
        h["id"]: h
        for repo in yaml.safe_load((ROOT / ".pre-commit-config.yaml").read_text())["repos"]
        for h in repo["hooks"]
    }
    assert set(hooks) == set(ci)
    for hook_id, command in ci.items():
        entry = shlex.split(hooks[hook_id]["entry"])
        assert entry[:4] == [".tools/bin/uv", "run", "--locked", "--no-sync"], entry  # the locked environment
        assert entry[4:] == command, (hook_id, entry)
        assert hooks[hook_id]["pass_filenames"] is False  # the whole paths, as CI, not only the staged files


def test_the_license_file_is_the_one_pyproject_declares():
    assert 'license = "Apache-2.0"' in (ROOT / "pyproject.toml").read_text()
    text = (ROOT / "LICENSE").read_text()
    assert text.split("\n")[1].strip() == "Apache License" or "Apache License" in text.split("\n")[0]
    assert "Version 2.0, January 2004" in text and "END OF TERMS AND CONDITIONS" in text
