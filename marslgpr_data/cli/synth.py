"""`marslgpr-data synth`: the synthetic Mars-analog world as real bags."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from ..bags.formats import BagFormat
from ..words import plural
from ._common import app, human_bytes, note, progress_messages, quiet, say, stop, task_advancer, warn

FORMAT_CHOICES = (*(f.value for f in BagFormat), "all")
LARGE_BYTES = 5_000_000_000
"""A run with the cameras that writes more than this is announced as a warning (also with --quiet)."""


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
    of every file. OUT_DIR must be new or empty. The size the run will write is printed before
    its first byte is (the cameras make it large: about 2.2 GB a minute per format).
    """
    from ..synth import SynthConfig, synthesize

    formats = list(BagFormat) if fmt == "all" else [BagFormat(fmt)]
    site_names = [s.strip() for s in sites.split(",") if s.strip()]
    config = SynthConfig(duration_s=duration, cameras=cameras)
    progress = progress_messages()
    announced: list[bool] = []

    def on_sequence(plan: Any, total: int) -> Any:
        if not announced:  # the request passed the library's checks, and nothing is written yet
            announce_size(out_dir, sequences, config, formats)
            announced.append(True)
        return task_advancer(progress, f"{plan.name} ({plan.site})", total)

    try:
        manifest = synthesize(
            out_dir,
            sequences=sequences,
            sites=site_names,
            formats=formats,
            config=config,
            seed=seed,
            test_sequences=test_sequences,
            on_sequence=on_sequence,
        )
    finally:
        stop(progress)
    if not quiet():
        _print_manifest(out_dir, manifest)


def announce_size(out_dir: Path, sequences: int, config: Any, formats: list[BagFormat]) -> None:
    """What the run will write, on stderr: a note, or a warning with the cameras over ``LARGE_BYTES``."""
    from ..synth.generate import estimate_bytes

    needed = estimate_bytes(sequences, config, formats)
    what = (
        f"{plural(sequences, 'sequence')} of {config.duration_s:g} s in {plural(len(formats), 'bag format')}"
        f"{', with the cameras' if config.cameras else ''}"
    )
    if config.cameras and needed > LARGE_BYTES:
        without = estimate_bytes(sequences, dataclasses.replace(config, cameras=False), formats)
        warn(
            f"this writes up to {human_bytes(needed)} into {out_dir} ({what}); the camera images are almost "
            f"all of it: --no-cameras writes about {human_bytes(without)}"
        )
    else:
        note(f"writing up to {human_bytes(needed)} into {out_dir} ({what})")


def _print_manifest(out_dir: Path, manifest: Any) -> None:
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
    total = sum(f.size or 0 for entry in manifest.sequences for f in entry.files)
    say(f"wrote {plural(len(manifest.sequences), 'sequence')}, {human_bytes(total)}, into {out_dir}")
