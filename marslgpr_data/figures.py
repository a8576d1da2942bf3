"""Figures without a screen: the one place that imports matplotlib (the ``plot`` extra), for the
plots of ``datasets`` and of ``baselines``; without it, one line says which extra to install."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .errors import UsageError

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
