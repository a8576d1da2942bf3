"""``synthesize``: write a directory of synthetic MarsLGPR-like sequences, safely.

Layout of ``OUT_DIR``::

    manifest.json                      what was written: files, sizes, sha256, site, seed
    01-12-17-01-44/
        ros1/01-12-17-01-44.bag        ROS1 bag
        ros2-mcap/01-12-17-01-44/      ROS2 bag directory (metadata.yaml + .mcap)
        ros2-sqlite/01-12-17-01-44/    ROS2 bag directory (metadata.yaml + .db3)
        cmu-gpr/{gpr_meas,imu_meas,we_odom_meas,ts_meas}.csv   the CMU-GPR layout (``cmu.py``)
        01-12-17-01-44-cmu-gpr.zip     the same four files, zipped as CMU-GPR ships a sequence
        01-12-17-01-44_poses.txt       RTAB-Map-like reference poses (TUM)
        01-12-17-01-44_truth.npz       the truth (numpy .npz)

Each sequence is written into a hidden staging directory and renamed into place when
complete; ``manifest.json`` is written last. Bad input is refused before anything is written.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from .. import __version__
from ..bags import BagFormat
from ..catalogue import MANIFEST_NAME, FileEntry, Manifest, SequenceEntry, write_manifest
from ..errors import OutputError, ParameterError, UsageError
from ..topics import TopicMap, load_topics
from .cmu import cmu_gpr_rows, write_cmu_gpr
from .output import CsvFormat, OutputFormat, bag_formats, parse_formats, write_bags, write_reference, write_truth
from .sequence import SynthConfig, simulate
from .sites import SITES, get_site

SYNTHETIC_DATASET = "marslgpr-synthetic"
MDRS_TIMEZONE = timezone(timedelta(hours=-7), "MST")
"""Sequence names are the local time at the Mars Desert Research Station."""


@dataclass(frozen=True)
class SequencePlan:
    name: str
    site: str
    start: datetime
    index: int
    split: str


def default_test_count(count: int) -> int:
    """About one test sequence in eight, as the paper's 4 test beside 35 training sequences."""
    return 0 if count < 2 else max(1, round(count / 8))


def plan_sequences(
    count: int, duration_s: float, sites: Sequence[str], seed: int, test_count: int | None = None
) -> list[SequencePlan]:
    """Names, sites, start times and splits: January 2024 field days, as the real sequences are
    named. Sites are used in the order given, round robin; each sequence gets a fresh random
    ground. The last ``test_count`` sequences form the test split (default: one in eight).
    """
    tests = default_test_count(count) if test_count is None else test_count
    rng = np.random.default_rng([seed, 0x5EED])
    day = datetime(2024, 1, int(rng.integers(10, 16)), int(rng.integers(9, 12)), tzinfo=MDRS_TIMEZONE)
    start = day + timedelta(seconds=int(rng.integers(0, 3600)))
    plans = []
    for i in range(count):
        split = "test" if i >= count - tests else "train"
        plans.append(SequencePlan(start.strftime("%m-%d-%H-%M-%S"), sites[i % len(sites)], start, i, split))
        start += timedelta(seconds=int(duration_s + rng.integers(60, 900)))
        if start.hour >= 17:  # the field day is over: next morning
            start = (start + timedelta(days=1)).replace(hour=9) + timedelta(seconds=int(rng.integers(0, 3600)))
    return plans


CMU_GPR_BYTES_PER_S = 2 * (5 * 1420 + 201 * 270 + 50 * 45 + 5 * 60)
"""The CMU-GPR CSV files of a second (GPR, IMU, wheels, total station), twice: the folder and
its zip (counted as if it did not compress). No camera images: the layout has none from synth."""


def estimate_bytes(count: int, config: SynthConfig, formats: Sequence[OutputFormat]) -> int:
    """A generous estimate of what the run will write, to refuse a run that cannot fit."""
    per_second = 200 * 4 * 5 + 400 * 200 + 700 * 50 + 800 * 50  # GPR, IMU, joints, odom
    if config.cameras:
        width, height = config.camera_size
        per_second += 2 * width * height * 4 * config.sensors.camera_rate_hz
    per_second *= len(bag_formats(formats))
    if CsvFormat.CMU_GPR in formats:
        per_second += CMU_GPR_BYTES_PER_S
    return int(count * per_second * config.duration_s * 1.1) + 10_000_000


def _check_output_dir(out_dir: Path) -> None:
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"{out_dir} is a file; give synth a new or empty directory")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        raise UsageError(f"{out_dir} is not empty; give synth a new or empty directory (it never overwrites)")


def synthesize(
    out_dir: str | Path,
    *,
    sequences: int = 2,
    sites: Sequence[str] = tuple(SITES),
    formats: str | Sequence[OutputFormat | str] = (BagFormat.ROS1,),
    config: SynthConfig | None = None,
    seed: int = 0,
    test_sequences: int | None = None,
    topics: TopicMap | None = None,
    on_sequence: Callable[[SequencePlan, int], Callable[[int], None] | None] | None = None,
) -> Manifest:
    """Simulate ``sequences`` sequences and write them under ``out_dir``; return the manifest.

    ``formats`` are bag formats (``BagFormat``), CSV layouts (``CsvFormat``: ``cmu-gpr``) or their
    names, each name possibly a comma-separated list; ``all`` is the three bag formats. Every
    format is written from the same simulation.

    ``on_sequence(plan, total)`` is called before each sequence is written and may return a
    callback that receives the number of messages (and CSV rows) written as they are written;
    ``total`` counts both.
    """
    config = config or SynthConfig()
    out_dir = Path(out_dir)
    fmts = _check_request(out_dir, sequences, sites, formats, config, test_sequences)
    topics = topics or load_topics()
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create it ({exc.strerror or exc}); pick another directory") from exc
    entries = []
    staging: Path | None = None
    try:
        for plan in plan_sequences(sequences, config.duration_s, sites, seed, test_sequences):
            staging = out_dir / f".{plan.name}.partial"
            entries.append(_write_sequence(plan, staging, out_dir, fmts, config, seed, topics, on_sequence))
            staging = None
        info = {"generator": f"marslgpr-data {__version__} synth", "seed": seed, "topics": topics.name}
        manifest = Manifest(SYNTHETIC_DATASET, tuple(entries), (), info, str(out_dir / MANIFEST_NAME))
        write_manifest(manifest, out_dir / MANIFEST_NAME)
    except BaseException as exc:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
        if created and not any(out_dir.iterdir()):
            out_dir.rmdir()
        if isinstance(exc, OSError):
            where = exc.filename or staging or out_dir
            raise OutputError(
                f"{where}: cannot write ({exc.strerror or exc}); the unfinished sequence was removed, "
                f"free space or pick another directory and run synth again into an empty one"
            ) from exc
        raise
    return manifest


def _check_request(
    out_dir: Path,
    sequences: int,
    sites: Sequence[str],
    formats: str | Sequence[OutputFormat | str],
    config: SynthConfig,
    test_sequences: int | None,
) -> list[OutputFormat]:
    """Refuse bad input, and a run that cannot fit, before anything is written."""
    if sequences < 1:
        raise ParameterError("sequences", f"must be at least 1, not {sequences}")
    if test_sequences is not None and not 0 <= test_sequences <= sequences:
        raise ParameterError("test_sequences", f"must lie between 0 and sequences ({sequences}), not {test_sequences}")
    if not config.duration_s > 0:
        raise ParameterError("duration_s", f"must be a positive number of seconds, not {config.duration_s:g}")
    if not sites:
        raise ParameterError("sites", f"must name at least one site; choose from {', '.join(SITES)}")
    for name in sites:
        get_site(name)
    fmts = parse_formats(formats)
    _check_output_dir(out_dir)
    needed = estimate_bytes(sequences, config, fmts)
    probe = out_dir if out_dir.exists() else next(p for p in out_dir.absolute().parents if p.exists())
    free = shutil.disk_usage(probe).free
    if needed > free:
        raise UsageError(
            f"{out_dir}: about {needed / 1e9:.1f} GB needed but {free / 1e9:.1f} GB free; "
            "write elsewhere, or use fewer sequences, a shorter duration_s (--duration) or no cameras (--no-cameras)"
        )
    return fmts


def _write_sequence(
    plan: SequencePlan,
    staging: Path,
    out_dir: Path,
    fmts: list[OutputFormat],
    config: SynthConfig,
    seed: int,
    topics: TopicMap,
    on_sequence: Callable[[SequencePlan, int], Callable[[int], None] | None] | None,
) -> SequenceEntry:
    """Simulate one sequence, write it into ``staging``, rename it into place; its manifest entry."""
    site = get_site(plan.site)
    start_ns = int(plan.start.timestamp()) * 1_000_000_000
    seq = simulate(plan.name, site, start_ns, config, np.random.SeedSequence([seed, plan.index]))
    bags, cmu = bag_formats(fmts), CsvFormat.CMU_GPR in fmts
    total = (sum(seq.message_counts().values()) if bags else 0) + (sum(cmu_gpr_rows(seq).values()) if cmu else 0)
    progress = on_sequence(plan, total) if on_sequence else None
    staging.mkdir(parents=True, exist_ok=True)
    if bags:
        write_bags(seq, staging, bags, topics, progress)
    if cmu:
        write_cmu_gpr(seq, staging, progress)
    write_reference(seq, staging / topics.reference_path(plan.name))
    write_truth(seq, staging / f"{plan.name}_truth.npz")
    final = out_dir / plan.name
    staging.rename(final)
    files = tuple(FileEntry.describe(p, out_dir) for p in sorted(final.rglob("*")) if p.is_file())
    synthetic = {
        "site": site.name,
        "duration_s": config.duration_s,
        "seed": [seed, plan.index],
        "start_time": plan.start.isoformat(),
        "formats": [f.value for f in fmts],
        "cameras": config.cameras and bool(bags),  # the CMU-GPR layout gets no images
        "compressed": config.compress and bool(bags),
        "slip_mean": float(seq.slip.mean()),
        "message_counts": seq.message_counts(),
    }
    if cmu:
        synthetic["cmu_gpr_rows"] = cmu_gpr_rows(seq)
    return SequenceEntry(plan.name, plan.split, files, {"synthetic": synthetic})
