"""scripts/mutation_check.py finds each mutation by its exact source line, so an edit of a formula's
line (an annotation, a cast) silently retires the mutation from the run: checked here on every CI
run, without running the mutations themselves (docs/testing.md)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("mutation_check", ROOT / "scripts" / "mutation_check.py")
assert _spec is not None and _spec.loader is not None
mutation_check = importlib.util.module_from_spec(_spec)
sys.modules["mutation_check"] = mutation_check  # its dataclasses resolve their module by name
_spec.loader.exec_module(mutation_check)


@pytest.mark.parametrize("mutation", mutation_check.MUTATIONS, ids=lambda m: m.name)
def test_each_mutation_still_finds_its_line_once(mutation):
    source = (ROOT / mutation.file).read_text()
    assert source.count(mutation.original) == 1, f"{mutation.file}: {mutation.original!r}"
    assert mutation.mutated != mutation.original
    for test in mutation.tests:
        assert (ROOT / test.split("::")[0]).is_file(), test
