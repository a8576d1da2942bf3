"""`marslgpr-data download`, `manifest build` and `manifest pin`: datasets from their mirrors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from ..catalogue import MANIFEST_NAME, SPLITS
from ..errors import OutputError
from ..words import plural
from ._common import add_task, app, detail, human_bytes, progress_bytes, say, stderr, stop, task_advancer, warn

stdout = Console()
"""Listings and the problems they find; summaries go through ``say`` (silenced by --quiet)."""


@app.command()
@click.option(
    "--dataset",
    metavar="NAME|MANIFEST",
    help="A shipped dataset (marslgpr, cmu-gpr) or a manifest file. Optional with --mirror.",
)
@click.option(
    "--mirror", metavar="URL", help="A mirror that publishes URL/manifest.json; its files and base URLs are used."
)
@click.option("--dest", required=True, type=click.Path(path_type=Path), help="Directory to download into.")
@click.option("--sequences", "names", multiple=True, help="Only these sequences (repeat or separate by commas).")
@click.option("--split", type=click.Choice(SPLITS), help="Only the sequences of this split.")
@click.option("--jobs", default=4, show_default=True, help="Files fetched in parallel.")
@click.option("--dry-run", is_flag=True, help="Show what would be fetched and the total; fetch nothing.")
@click.option(
    "--verify-only",
    is_flag=True,
    help="Re-check size and sha256 of what is on disk (a zip with no published sha256: size, CRCs); fetch nothing.",
)
def download(
    dataset: str | None,
    mirror: str | None,
    dest: Path,
    names: tuple[str, ...],
    split: str | None,
    jobs: int,
    dry_run: bool,
    verify_only: bool,
) -> None:
    """Download a dataset's sequences into --dest: resumable, verified, parallel.

    Each file comes from its own URL (cmu-gpr: Google Drive, whose confirmation page is passed)
    or from the mirrors. It streams into NAME.part and resumes where it stopped (HTTP Range,
    checked against the server's ETag or Last-Modified); its size and sha256 are verified before
    it is renamed into place. A zip without a published sha256 (cmu-gpr) is checked by its
    published size and every member's CRC only; `manifest pin` then records its sha256. A web
    page instead of the file (a used-up Drive quota, a sign-in page) is never kept: the error
    says what to do. Files already present and verified are skipped; connection errors and 5xx
    are retried with backoff, then the next mirror is tried. Ctrl-C stops at once, keeping each
    unfinished NAME.part for the next run to resume. Exit codes: 0 done, 1 a file failed (or
    another download holds --dest), 2 a wrong command line, 130 interrupted.
    """
    sequences = [n.strip() for item in names for n in item.split(",") if n.strip()] or None
    select: dict[str, Any] = {"mirror": mirror, "sequences": sequences, "split": split}
    if verify_only:
        _verify_only(dataset, dest, select)
    elif dry_run:
        _dry_run(dataset, dest, select)
    else:
        _download(dataset, dest, jobs, select)


def _problem(outcome: Any) -> None:
    stdout.print(f"{outcome.status}: {outcome.path}: {outcome.message}", markup=False, highlight=False, soft_wrap=True)


def _say_crc_only(summary: Any) -> None:
    """Say which files were accepted without a sha256, and how to pin one."""
    accepted = summary.crc_only
    if accepted:
        say(
            f"{plural(len(accepted), 'file')} checked by size and CRC only (no sha256 is published); "
            "`marslgpr-data manifest pin` writes a manifest with the sha256 of what was received"
        )


def _size(entry: Any) -> str:
    return human_bytes(entry.size) if entry.size is not None else f"{entry.published_size} (as published)"


def _verify_only(dataset: str | None, dest: Path, select: dict[str, Any]) -> None:
    from ..download import FileStatus, verify

    progress = progress_bytes()
    bar: list[Any] = []

    def on_start(total: int) -> None:
        bar.append(add_task(progress, "verifying", total))

    try:
        summary = verify(dataset, dest, on_start=on_start, on_bytes=lambda n: progress.advance(bar[0], n), **select)
    finally:
        stop(progress)
    for o in summary.outcomes:
        if o.status is FileStatus.OK:
            detail(f"ok: {o.path}" + (" (size and CRC only)" if o.crc_only else ""))
        else:
            _problem(o)
    ok = summary.count(FileStatus.OK)
    say(f"{plural(len(summary.outcomes), 'file')}: {ok} ok, {len(summary.failed)} missing, corrupt or unpublished")
    _say_crc_only(summary)
    if summary.failed:
        raise click.exceptions.Exit(1)


def _dry_run(dataset: str | None, dest: Path, select: dict[str, Any]) -> None:
    from ..download import plan
    from ..download.verification import VerifiedRecord, check_on_disk

    the_plan = plan(dataset, dest, **select)
    record = VerifiedRecord(dest)
    table = Table(title=f"{the_plan.manifest.dataset} -> {dest}")
    for column in ("file", "size", "on disk"):
        table.add_column(column)
    for task in the_plan.tasks:
        state = check_on_disk(task, record, verify=False)
        table.add_row(task.entry.path, _size(task.entry), str(state))
    stdout.print(table)
    total = human_bytes(the_plan.total_bytes)
    rounded = "" if the_plan.exact else " (some sizes only as published, rounded)"
    say(f"{plural(len(the_plan.tasks), 'file')}, {'' if the_plan.exact else 'about '}{total} in all{rounded}")
    for o in the_plan.unpublished:
        _problem(o)
    if the_plan.unpublished:
        raise click.exceptions.Exit(1)


def _download(dataset: str | None, dest: Path, jobs: int, select: dict[str, Any]) -> None:
    from ..download import FileStatus
    from ..download import download as run_download

    progress = progress_bytes()
    overall: list[Any] = []
    files: dict[str, Any] = {}

    def on_start(the_plan: Any, needed: int) -> None:
        progress.start()
        overall.append(progress.add_task("all files", total=needed or None))

    def on_bytes(task: Any, done: int) -> None:
        key = task.entry.path
        if key not in files:
            files[key] = [progress.add_task(f"  {key}", total=task.entry.size_about or None), 0]
        tid, last = files[key]
        progress.update(tid, completed=done)
        progress.advance(overall[0], done - last)
        files[key][1] = done

    def on_outcome(task: Any, outcome: Any) -> None:
        bar = files.pop(outcome.path, None)
        if bar is not None:
            progress.remove_task(bar[0])
        if outcome.status in (FileStatus.DOWNLOADED, FileStatus.RESUMED, FileStatus.SKIPPED):
            detail(f"{outcome.status} {outcome.path}" + (f": {outcome.message}" if outcome.message else ""))

    try:
        summary = run_download(
            dataset, dest, jobs=jobs, on_start=on_start, on_bytes=on_bytes, on_outcome=on_outcome, **select
        )
    finally:
        stop(progress)
    got = summary.count(FileStatus.DOWNLOADED, FileStatus.RESUMED)
    say(
        f"{plural(len(summary.outcomes), 'file')}: downloaded {got} ({summary.count(FileStatus.RESUMED)} resumed), "
        f"skipped {summary.count(FileStatus.SKIPPED)} (present and verified), failed {len(summary.failed)}"
    )
    _say_crc_only(summary)
    for o in summary.failed:
        stderr.print(f"error: {o.path}: {o.message}", markup=False, highlight=False, soft_wrap=True)
    if summary.failed:
        raise click.exceptions.Exit(1)


@app.group()
def manifest() -> None:
    """Dataset manifests: build one for a directory of files (to host a mirror), pin one to what was downloaded."""


@manifest.command("build")
@click.argument("directory", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--base-url", help="URL the directory will be served from (recorded as the mirror).")
@click.option("--dataset", "dataset_name", help="Dataset name (default: an existing manifest's, or the directory's).")
def manifest_build(directory: Path, base_url: str | None, dataset_name: str | None) -> None:
    """Write DIRECTORY/manifest.json listing every file below it with its size and sha256.

    Each top-level directory is one sequence. Splits and descriptions of an existing
    manifest.json are kept. A link to a file inside DIRECTORY is listed like that file; a
    dangling link or a link to a directory is skipped with a warning; a link that leads
    outside DIRECTORY is refused. Serve DIRECTORY over HTTP and users can fetch it with
    `marslgpr-data download --mirror URL --dest DIR`.
    """
    from ..catalogue import build_manifest, published_bytes, write_manifest

    progress = progress_bytes()
    try:
        total = published_bytes(directory)
        built = build_manifest(
            directory, base_url, dataset_name, on_warning=warn, on_bytes=task_advancer(progress, "hashing", total)
        )
    finally:
        stop(progress)
    try:
        write_manifest(built, directory / MANIFEST_NAME)
    except OSError as exc:
        raise OutputError(f"{directory / MANIFEST_NAME}: cannot write ({exc.strerror or exc})") from None
    files = [f for s in built.sequences for f in s.files]
    say(
        f"wrote {directory / MANIFEST_NAME}: {plural(len(built.sequences), 'sequence')}, "
        f"{plural(len(files), 'file')}, {human_bytes(sum(f.size or 0 for f in files))}"
    )


@manifest.command("pin")
@click.option("--dataset", required=True, metavar="NAME|MANIFEST", help="A shipped dataset or a manifest file.")
@click.option(
    "--dest",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="The directory the dataset was downloaded into.",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="The manifest file to write (never the shipped manifest, nor the one read).",
)
def manifest_pin(dataset: str, dest: Path, out: Path) -> None:
    """Write --out: the --dataset manifest with the exact size and sha256 of each file
    downloaded into --dest whose sha256 the manifest lacks.

    The sizes and sha256 are those recorded when the files were downloaded and checked (by
    size and CRC only); a file changed since, or not downloaded, is left as it was, with a
    warning. Download with `--dataset OUT` later and every pinned file is verified exactly.
    """
    from ..download import pin

    result = pin(dataset, dest, out)
    for path, why in result.left:
        warn(f"{path}: not pinned: {why}")
    say(
        f"wrote {out}: {plural(len(result.pinned), 'file')} pinned (exact size and sha256), "
        f"{len(result.left)} still without a sha256"
    )
