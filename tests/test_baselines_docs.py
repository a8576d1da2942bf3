"""The worked example of docs/baselines.md ("Your own model") runs as written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "baselines.md"
DATA_LINE = 'DATA = "h5/"'


def _own_model_example() -> str:
    section = DOC.read_text().split("## Your own model", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "the section has one example"
    assert DATA_LINE in blocks[0]
    return blocks[0]


def test_your_own_model_trains_and_evaluates_as_the_docs_say(h5_world: Path, tmp_path: Path) -> None:
    (tmp_path / "my_model.py").write_text(_own_model_example().replace(DATA_LINE, f"DATA = {str(h5_world)!r}"))
    done = subprocess.run(
        [sys.executable, "my_model.py"], cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr
    rows = [line for line in done.stdout.splitlines() if line.startswith("| ")]
    assert any(line.startswith("| TinyCNN |") for line in rows), done.stdout
    assert any(line.startswith("| Wheel encoders |") for line in rows)
    run = tmp_path / "runs" / "tinycnn"
    assert (run / "run.json").is_file() and (run / "checkpoints" / "epoch-0003.pt").is_file()
    # Another process, the command line, finds the model again through the module run.json names.
    again = subprocess.run(
        [sys.executable, "-m", "marslgpr_data", "evaluate", str(run), "--data", str(h5_world), "--no-plots"],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert again.returncode == 0, again.stderr
    assert "| TinyCNN |" in again.stdout
    assert (
        list((run / "predictions" / "test").glob("*.h5"))
        and (run / "evaluation" / "test" / "displacement.md").is_file()
    )
