"""`marslgpr-data synth`: the synthetic Mars-analog world as real bags (and CMU-GPR CSV files)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from ..errors import ParameterError
from ..words import plural
from ._common import app, human_bytes, note, progress_messages, quiet, say, stop, task_advancer, warn

LARGE_BYTES = 5_000_000_000
"""A run with the cameras that writes more than this is announced as a warning (also with --quiet)."""


class FormatList(click.ParamType):
    """``--format``: one output format name or several, comma-separated (``ros1,cmu-gpr``)."""

    name = "format"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        from ..synth.output import parse_formats

        if isinstance(value, tuple):  # already converted
            return value
        try:
            return tuple(parse_formats(value))
        except ParameterError as exc:
            self.fail(exc.problem.removeprefix("holds "), param, ctx)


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
    "formats",
    type=FormatList(),
    multiple=True,
    default=["ros1"],
    show_default=True,
    metavar="FORMAT[,FORMAT...]",
    help="What to write: ros1, ros2-mcap, ros2-sqlite (bags), cmu-gpr (the CMU-GPR dataset's CSV files and "
    "their zip), or all (the three bag formats). Several, comma-separated or repeated, are written from the "
    "same simulation.",
)
@click.option(
    "--cameras/--no-cameras",
    default=False,
    show_default=True,
    help="Also write the two ZED image topics into the bags (about 2.2 GB a minute per bag format); "
    "the cmu-gpr files get no camera images.",
)
@click.option(
    "--compress/--no-compress",
    default=False,
    show_default=True,
    help="Compress the bags' chunks as their recorders can: lz4 for ros1, zstd for ros2-mcap "
    "(ros2-sqlite is never compressed).",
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
    formats: tuple[tuple[Any, ...], ...],
    cameras: bool,
    compress: bool,
    seed: int,
    test_sequences: int | None,
) -> None:
    """Write synthetic Mars-analog sequences into OUT_DIR as real ROS bags.

    Each sequence drives a simulated Husky over a fresh random site and records the topics of
    the real MarsLGPR bags (GPR, IMU, wheels, odometry, optionally the cameras), an
    RTAB-Map-like reference pose file, the truth, and a manifest.json with the size and sha256
    of every file. With --format cmu-gpr it also (or only) writes the same data as the CMU-GPR
    dataset ships a sequence: gpr_meas.csv (int16 counts), imu_meas.csv, we_odom_meas.csv and
    ts_meas.csv in <seq>/cmu-gpr/, and their zip. OUT_DIR must be new or empty. The size the run
    will write is printed before its first byte is (the cameras make it large: about 2.2 GB a
    minute per bag format).
    """
    from ..synth import SynthConfig, synthesize

    chosen = list(dict.fromkeys(f for group in formats for f in group))
    site_names = [s.strip() for s in sites.split(",") if s.strip()]
    config = SynthConfig(duration_s=duration, cameras=cameras, compress=compress)
    progress = progress_messages()
    announced: list[bool] = []

    def on_sequence(plan: Any, total: int) -> Any:
        if not announced:  # the request passed the library's checks, and nothing is written yet
            announce_size(out_dir, sequences, config, chosen)
            announced.append(True)
        return task_advancer(progress, f"{plan.name} ({plan.site})", total)

    try:
        manifest = synthesize(
            out_dir,
            sequences=sequences,
            sites=site_names,
            formats=chosen,
            config=config,
            seed=seed,
            test_sequences=test_sequences,
            on_sequence=on_sequence,
        )
    finally:
        stop(progress)
    if not quiet():
        _print_manifest(out_dir, manifest)


def announce_size(out_dir: Path, sequences: int, config: Any, formats: list[Any]) -> None:
    """What the run will write, on stderr: a note, or a warning with the cameras over ``LARGE_BYTES``."""
    from ..synth.generate import estimate_bytes
    from ..synth.output import CsvFormat, bag_formats

    needed = estimate_bytes(sequences, config, formats)
    bags = len(bag_formats(formats))
    layouts = [plural(bags, "bag format")] if bags else []
    if CsvFormat.CMU_GPR in formats:
        layouts.append("the CMU-GPR CSV layout")
    cameras = config.cameras and bags
    what = (
        f"{plural(sequences, 'sequence')} of {config.duration_s:g} s in {' and '.join(layouts)}"
        f"{', with the cameras' if cameras else ''}"
    )
    if cameras and needed > LARGE_BYTES:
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
