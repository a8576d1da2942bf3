"""`marslgpr-data plot`: one picture of a converted sequence."""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import UsageError
from ._common import app, detail, say


@app.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    help="PNG to write (default: FILE with .png for .h5, beside it).",
)
@click.option(
    "--filters",
    type=click.Choice(["paper", "none"]),
    default="paper",
    show_default=True,
    help="B-scan filter chain of the second radargram: the paper's, or none.",
)
@click.option(
    "--filter-window",
    type=int,
    help="Filter consecutive blocks of this many traces, as a model sees windows (default: the whole sequence).",
)
@click.option("--slip-window", default=5.0, show_default=True, help="Seconds of the moving window of the slip ratio.")
@click.option("--speed-window", default=2.0, show_default=True, help="Seconds of the moving mean of the speeds.")
@click.option("--site", help="Site to name in the title when the file does not record one.")
@click.option("--dpi", default=100, show_default=True, help="Pixels per inch of the PNG (13 x 12.5 inches).")
def plot(
    file: Path,
    out: Path | None,
    filters: str,
    filter_window: int | None,
    slip_window: float,
    speed_window: float,
    site: str | None,
    dpi: int,
) -> None:
    """Draw a converted sequence FILE.h5 as one PNG and print the path written.

    Five panels: the radargram as converted and filtered, against the distance along the
    track; the reference trajectory against wheel odometry and odometry dead reckoning; the
    speed and the slip (encoder over reference distance) over time. Stretches where the
    reference is masked are shaded. A stream the file lacks leaves a note in its panel.
    Needs matplotlib (pip install 'marslgpr-data[plot]'); see docs/plot.md.
    """
    from ..datasets.plot import plot_sequence

    if not file.exists():
        raise UsageError(f"{file}: no such file")
    if file.is_dir():
        raise UsageError(f"{file}: is a directory; give one converted FILE.h5")
    if dpi < 10:
        raise UsageError(f"--dpi must be at least 10, not {dpi}")
    target = out if out is not None else file.with_suffix(".png")
    if target.resolve() == file.resolve():
        raise UsageError(f"{target}: is the input file; give another --out")
    if not target.parent.is_dir():
        raise UsageError(f"{target.parent}: no such directory for --out")
    detail(f"reading {file}")
    plot_sequence(
        file,
        target,
        filters=None if filters == "none" else "paper",
        filter_window=filter_window,
        slip_window_s=slip_window,
        speed_window_s=speed_window,
        site=site,
        dpi=dpi,
    )
    say(str(target))
