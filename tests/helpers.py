"""Helpers for the tests: reading what the synthetic world wrote."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def load_truth(root: Path, name: str) -> dict[str, np.ndarray]:
    with np.load(root / name / f"{name}_truth.npz") as data:
        return {k: data[k] for k in data.files}


def load_manifest(root: Path) -> dict:
    return json.loads((root / "manifest.json").read_text())
