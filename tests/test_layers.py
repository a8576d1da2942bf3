"""The package's layers point one way, as docs/index.md draws them.

Every module's imports are read from its source (AST), resolved to the package's top-level
parts, and checked against the allowed arrows. A second test imports the loading layer in a
fresh interpreter and checks that it pulls in neither the HTTP stack nor POSIX-only modules.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import marslgpr_data

PACKAGE = Path(marslgpr_data.__file__).parent
ROOT = "marslgpr_data"

BASE = {
    "errors",
    "resources",
    "platform",
    "sensors",
    "topics",
    "checksums",
    "atomic",
    "interrupt",
    "words",
    "figures",
    "__init__",
}
"""Imported by anything; they import only each other (the root ``__init__`` gives ``__version__``)."""
LAYERS: dict[str, set[str]] = {
    "bags": BASE,
    "h5": BASE,
    "catalogue": BASE,
    "convert": BASE | {"bags", "h5", "catalogue"},
    "synth": BASE | {"bags", "catalogue"},
    "download": BASE | {"catalogue"},
    "datasets": BASE | {"h5", "catalogue"},
    "metrics": BASE,
    "baselines": BASE | {"h5", "catalogue", "datasets", "metrics"},
    "report": BASE | {"h5", "catalogue", "datasets", "metrics", "baselines"},
    "cli": BASE
    | {"bags", "h5", "catalogue", "convert", "synth", "download", "datasets", "metrics", "baselines", "report"},
    "__main__": {"cli"},
    "__init__": BASE | {"datasets"},  # only inside __getattr__: ``marslgpr_data.SequenceDataset`` on first use
}
"""What each part may import besides itself. ``datasets`` never imports convert, synth or download."""


def _part(module: str) -> str:
    """``marslgpr_data.convert.run`` -> ``convert``; the root package -> ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _module_name(path: Path, package: Path = PACKAGE) -> str:
    rel = path.relative_to(package.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


ROOT_LAZY = {"SequenceDataset": "datasets", "MarsLGPRDataModule": "datasets", "FilterChain": "datasets"}
"""Names the root package's ``__getattr__`` imports from a part on first use."""


def _root_name(name: str, package_dir: Path) -> str:
    """What ``from marslgpr_data import name`` imports: a module, a lazy name's part, or the root."""
    if (package_dir / f"{name}.py").exists() or (package_dir / name).is_dir():
        return f"{ROOT}.{name}"
    return f"{ROOT}.{ROOT_LAZY[name]}" if name in ROOT_LAZY else ROOT


def imports_of(path: Path, package_dir: Path = PACKAGE) -> set[str]:
    """The package modules ``path`` imports, absolute (``from .. import x`` -> ``marslgpr_data.x``)."""
    name = _module_name(path, package_dir)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == ROOT}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            if target.split(".")[0] != ROOT:
                continue
            if target == ROOT:  # from marslgpr_data import x: x is a module or a name of the root
                found |= {_root_name(a.name, package_dir) for a in node.names}
            else:
                found.add(target)
    return found


def violations(package_dir: Path = PACKAGE) -> list[str]:
    bad = []
    for path in sorted(package_dir.rglob("*.py")):
        own = _part(_module_name(path, package_dir)) if path.parent != package_dir else path.stem
        allowed = LAYERS.get(own, BASE)
        for target in sorted(imports_of(path, package_dir)):
            part = _part(target)
            if part != own and part not in allowed:
                bad.append(f"{path.relative_to(package_dir.parent)} imports {target} ({own} -> {part})")
    return bad


def test_every_part_is_in_the_picture() -> None:
    parts = {
        p.stem if p.is_file() else p.name
        for p in PACKAGE.iterdir()
        if p.suffix == ".py" or (p / "__init__.py").exists()
    }
    assert parts <= BASE | set(LAYERS), f"place {sorted(parts - BASE - set(LAYERS))} in LAYERS and docs/index.md"


def test_imports_follow_the_layers() -> None:
    assert violations() == []


def test_the_checker_sees_wrong_arrows(tmp_path: Path) -> None:
    """The checker itself, on a copy of the package with three wrong arrows added."""
    copy = tmp_path / ROOT
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    with (copy / "datasets" / "windows.py").open("a") as f:
        f.write("\nfrom ..download.run import download\n\n\ndef f():\n    from .. import convert\n")
    with (copy / "errors.py").open("a") as f:
        f.write("\nimport marslgpr_data.h5.schema\n")
    with (copy / "h5" / "info.py").open("a") as f:
        f.write("\n\ndef g():\n    from marslgpr_data import SequenceDataset\n")
    assert violations(copy) == [
        "marslgpr_data/datasets/windows.py imports marslgpr_data.convert (datasets -> convert)",
        "marslgpr_data/datasets/windows.py imports marslgpr_data.download.run (datasets -> download)",
        "marslgpr_data/errors.py imports marslgpr_data.h5.schema (errors -> h5)",
        "marslgpr_data/h5/info.py imports marslgpr_data.datasets (h5 -> datasets)",
    ]


def _loaded_after(modules: str, watched: tuple[str, ...]) -> list[str]:
    code = f"import sys; import {modules}; print(sorted(m for m in {watched!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return ast.literal_eval(out.strip())


def test_the_loading_layer_needs_no_http_stack_and_no_other_layer() -> None:
    watched = ("requests", "urllib3", "marslgpr_data.download", "marslgpr_data.convert", "marslgpr_data.synth")
    assert _loaded_after("marslgpr_data.datasets", watched) == []


POSIX_ONLY = {"fcntl", "resource", "termios", "pwd", "grp"}


def test_posix_only_modules_are_imported_where_they_are_used() -> None:
    """``fcntl`` (the locks of convert and download) exists only on POSIX: a module-level
    import would stop every reader of files and manifests from importing elsewhere."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.parse(path.read_text()).body:
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            bad += [f"{path.relative_to(PACKAGE.parent)}: import {n}" for n in names if n.split(".")[0] in POSIX_ONLY]
    assert bad == []
