"""`marslgpr-data synth`: the synthetic Mars-analog world as real bags."""

from __future__ import annotations

from pathlib import Path

import click
from rich.console import Console
from rich.table import Table

from ..bags.formats import BagFormat
from ._common import app, progress_messages, stop, task_advancer

FORMAT_CHOICES = (*(f.value for f in BagFormat), "all")


@app.command()
@click.argument("out_dir", type=click.Path(path_type=Path))
@click.option("--sequences", "-n", default=2, show_default=True, help="How many sequences to write.")
@click.option("--duration", default=120.0, show_default=True, help="Length of each sequence in seconds.")
@click.option(
    "--sites",
    default="sand,clay,wash,concrete",
    show_default=True,
    help="Comma-separated terrain sites, used round robin (sand, clay, wash, concrete).",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(FORMAT_CHOICES),
    default="ros1",
    show_default=True,
    help="Bag format to write; 'all' writes the three formats of the same data.",
)
@click.option(
    "--cameras/--no-cameras",
    default=False,
    show_default=True,
    help="Also write the two ZED image topics (about 2.2 GB a minute per format).",
)
@click.option("--seed", default=0, show_default=True, help="Random seed; the same seed writes the same data.")
@click.option(
    "--test-sequences",
    type=int,
    help="How many of the last sequences form the test split (default: one in eight, at least one of two).",
)
def synth(
    out_dir: Path,
    sequences: int,
    duration: float,
    sites: str,
    fmt: str,
    cameras: bool,
    seed: int,
    test_sequences: int | None,
) -> None:
    """Write synthetic Mars-analog sequences into OUT_DIR as real ROS bags.

    Each sequence drives a simulated Husky over a fresh random site and records the topics of
    the real MarsLGPR bags (GPR, IMU, wheels, odometry, optionally the cameras), an
    RTAB-Map-like reference pose file, the truth, and a manifest.json with the size and sha256
    of every file. OUT_DIR must be new or empty.
    """
    from ..synth import SynthConfig, synthesize

    formats = list(BagFormat) if fmt == "all" else [BagFormat(fmt)]
    site_names = [s.strip() for s in sites.split(",") if s.strip()]
    progress = progress_messages()
    try:
        manifest = synthesize(
            out_dir,
            sequences=sequences,
            sites=site_names,
            formats=formats,
            config=SynthConfig(duration_s=duration, cameras=cameras),
            seed=seed,
            test_sequences=test_sequences,
            on_sequence=lambda plan, total: task_advancer(progress, f"{plan.name} ({plan.site})", total),
        )
    finally:
        stop(progress)
    table = Table(title=f"written to {out_dir}")
    for column in ("sequence", "split", "site", "duration", "files", "size"):
        table.add_column(column)
    for entry in manifest.sequences:
        size = sum(f.size or 0 for f in entry.files)
        table.add_row(
            entry.name,
            entry.split,
            entry.info["synthetic"]["site"],
            f"{entry.info['synthetic']['duration_s']:g} s",
            str(len(entry.files)),
            f"{size / 1e6:,.1f} MB",
        )
    Console().print(table)
