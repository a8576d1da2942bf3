"""Each runtime dependency is imported by the package: the rest belongs in an extra."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from pathlib import Path

import marslgpr_data

ROOT = Path(__file__).resolve().parents[1]
IMPORT_NAMES = {"pywavelets": "pywt", "dask[distributed]": "distributed"}
"""Distributions whose import name is not their name."""


def _imported_top_levels() -> set[str]:
    found = set()
    for path in Path(marslgpr_data.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                found.add(node.module.split(".")[0])
    return found


def test_every_runtime_dependency_is_imported_by_the_package() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = [re.split(r"[<>=!~ ]", d, maxsplit=1)[0].lower() for d in project["dependencies"]]
    modules = {n: IMPORT_NAMES.get(n, n.replace("-", "_")) for n in names}
    unused = sorted(n for n, m in modules.items() if m not in _imported_top_levels())
    assert unused == [], f"move {unused} to the extra (or the tests) that use them"


def _declared(project: dict) -> dict[str, str]:
    """Import name -> where it is declared: ``dependencies`` or the extra's name."""
    out = {}
    for where, requirements in [("dependencies", project["dependencies"]), *project["optional-dependencies"].items()]:
        for requirement in requirements:
            name = re.split(r"[<>=!~ ]", requirement, maxsplit=1)[0].lower()
            out[IMPORT_NAMES.get(name, name.replace("-", "_"))] = where
    return out


def test_every_third_party_import_of_the_package_is_declared() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    third_party = {m for m in _imported_top_levels() if m not in sys.stdlib_module_names and m != "marslgpr_data"}
    assert sorted(third_party - set(_declared(project))) == []
