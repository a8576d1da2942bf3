"""Where the files that ship with the package live.

``manifests/`` sits at the top of the repository and is copied into the wheel as
``marslgpr_data/manifests`` (see ``pyproject.toml``). An installed wheel finds it inside the
package; an editable install from a checkout finds it beside the package.
"""

from __future__ import annotations

from pathlib import Path

from .errors import ConfigError

_PACKAGE_DIR = Path(__file__).resolve().parent


def manifests_dir() -> Path:
    """Return the directory holding the shipped manifests and topic configs."""
    for candidate in (_PACKAGE_DIR / "manifests", _PACKAGE_DIR.parent / "manifests"):
        if candidate.is_dir():
            return candidate
    raise ConfigError(
        f"the shipped manifests were not found next to {_PACKAGE_DIR}; "
        "reinstall marslgpr-data (pip install --force-reinstall marslgpr-data)"
    )
