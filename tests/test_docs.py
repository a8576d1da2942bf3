"""The code of docs/loading.md runs as written on what `make demo` leaves."""

from __future__ import annotations

import contextlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "loading.md"
DEMO_ROOT = 'ROOT = "demo-out/h5/"'
"""The line by which a block of the page says it runs on `make demo`'s output."""


def _examples() -> list[str]:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    return [b for b in blocks if DEMO_ROOT in b]


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The directory `make demo` runs in, holding the bags and converted files it leaves in
    demo-out/: the `synth` and `convert` command lines the demo runs (`--quick`'s world), run
    through the CLI's entry point."""
    from marslgpr_data.cli import main
    from marslgpr_data.cli.report import demo_commands

    commands = demo_commands(Path("demo-out"), quick=True)
    assert [c[0] for c in commands] == ["synth", "convert"], commands
    cwd = tmp_path_factory.mktemp("make-demo")
    with contextlib.chdir(cwd):
        for args in commands:
            assert main([*args, "--quiet"]) == 0, args
    return cwd


def test_the_page_marks_its_runnable_examples() -> None:
    examples = _examples()
    assert len(examples) >= 3, "the quick start, the plain PyTorch loop and the Lightning loop"
    assert any("import lightning" not in e and "train_dataloader()" in e for e in examples)


@pytest.mark.parametrize("index", range(len(_examples())))
def test_the_documented_code_runs_on_the_demo_output(index: int, demo_dir: Path, tmp_path: Path) -> None:
    code = _examples()[index]
    if "import lightning" in code:
        pytest.importorskip("lightning")
    script = tmp_path / "example.py"
    script.write_text(code)
    # Run from where `make demo` ran, so the page's relative ROOT is used as written.
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=demo_dir)
    assert run.returncode == 0, run.stderr[-3000:]
