"""The code of docs/loading.md runs as written on what `make demo` leaves."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import click
import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "loading.md"
DEMO_ROOT = 'ROOT = "demo-out/h5/"'
"""The line by which a block of the page says it runs on `make demo`'s output."""


def _examples() -> list[str]:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    return [b for b in blocks if DEMO_ROOT in b]


def _defaults(command: click.Command) -> dict[str, Any]:
    return {p.name: p.default for p in command.params}


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The directory `make demo` runs in, holding what it leaves in demo-out/: `marslgpr-data synth
    demo-out/raw --sequences 2 --duration 60 --format all`, then `marslgpr-data convert
    demo-out/raw demo-out/h5`, through the library with the commands' own defaults."""
    from marslgpr_data.bags import BagFormat
    from marslgpr_data.cli.convert import convert as convert_command
    from marslgpr_data.cli.synth import synth as synth_command
    from marslgpr_data.convert import ConvertParams, convert
    from marslgpr_data.platform import HUSKY
    from marslgpr_data.synth import SynthConfig, synthesize

    cwd = tmp_path_factory.mktemp("make-demo")
    out = cwd / "demo-out"
    s = _defaults(synth_command)
    synthesize(
        out / "raw",
        sequences=2,
        sites=s["sites"].split(","),
        formats=list(BagFormat),
        config=SynthConfig(duration_s=60.0, cameras=s["cameras"]),
        seed=s["seed"],
    )
    c = _defaults(convert_command)
    platform = dataclasses.replace(HUSKY, wheel_radius=c["wheel_radius"], wheel_separation=c["wheel_separation"])
    params = ConvertParams(gpr_bound_mv=c["gpr_bound"], stack=c["stack"], keep_raw=c["keep_raw"], platform=platform)
    results = convert(out / "raw", out / "h5", params=params, checksums=c["checksums"])
    assert all(r.status == "converted" for r in results), [r.message for r in results]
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
