"""Figures without a screen: the one place that imports matplotlib (the ``plot`` extra), for the
plots of ``datasets`` and of ``baselines``; without it, one line says which extra to install."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

from .atomic import write_atomically
from .errors import OutputError, UsageError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

NEEDS_MATPLOTLIB = "plotting needs matplotlib: pip install 'marslgpr-data[plot]'"


def require_matplotlib() -> None:
    """Raise ``UsageError`` (``NEEDS_MATPLOTLIB``) now, before any work, if matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError(NEEDS_MATPLOTLIB) from None


def figure(figsize: tuple[float, float], dpi: float) -> Figure:
    """A matplotlib figure on the Agg canvas (no display, no pyplot state), constrained layout."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise UsageError(NEEDS_MATPLOTLIB) from None
    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, out: str | Path, dpi: float) -> Path:
    """Write ``fig`` as the PNG ``out``, whole or not at all (``OutputError`` naming it); its path."""
    target = Path(out)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    try:
        write_atomically(target, buffer.getvalue())
    except OSError as exc:
        raise OutputError(f"{target}: cannot write the picture ({exc.strerror or exc})") from None
    return target
