"""The training loops in docs/loading.md run as written."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "loading.md"


def _examples() -> list[str]:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    return [b for b in blocks if 'ROOT = "h5/"' in b]


@pytest.mark.parametrize("index", range(2))
def test_the_documented_loops_run(index: int, h5_world: Path, tmp_path: Path) -> None:
    code = _examples()[index]
    if "import lightning" in code:
        pytest.importorskip("lightning")
    code = code.replace('ROOT = "h5/"', f"ROOT = {str(h5_world)!r}").replace("range(2)", "range(1)")
    code = code.replace("max_epochs=2", "max_epochs=1, enable_progress_bar=False")
    script = tmp_path / "example.py"
    script.write_text(code)
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
