"""`marslgpr-data download` and `manifest build`: datasets from their mirrors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from ..errors import OutputError
from ._common import app, human_bytes, progress_bytes, stderr, stop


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
@click.option("--split", type=click.Choice(["train", "test"]), help="Only the sequences of this split.")
@click.option("--jobs", default=4, show_default=True, help="Files fetched in parallel.")
@click.option("--dry-run", is_flag=True, help="Show what would be fetched and the total; fetch nothing.")
@click.option("--verify-only", is_flag=True, help="Re-check size and sha256 of what is on disk; fetch nothing.")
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

    Each file streams into NAME.part and resumes where it stopped (HTTP Range, checked against
    the server's ETag or Last-Modified); its size and sha256 are verified before it is renamed
    into place. Files already present and verified are skipped; connection errors and 5xx are
    retried with backoff, then the next mirror is tried. Exits 1 if any file failed. Ctrl-C
    stops at once, keeping each unfinished NAME.part for the next run to resume (exit 130).
    """
    from ..download import download as run_download
    from ..download import plan, verify
    from ..download.run import VerifiedRecord, check_on_disk

    sequences = [n.strip() for item in names for n in item.split(",") if n.strip()] or None
    console = Console()
    if dry_run or verify_only:
        if verify_only:
            summary = verify(dataset, dest, mirror=mirror, sequences=sequences, split=split)
            outcomes = summary.outcomes
        else:
            the_plan = plan(dataset, dest, mirror=mirror, sequences=sequences, split=split)
            record = VerifiedRecord(dest)
            table = Table(title=f"{the_plan.manifest.dataset} -> {dest}")
            for column in ("file", "size", "on disk"):
                table.add_column(column)
            for task in the_plan.tasks:
                table.add_row(
                    task.entry.path, human_bytes(task.entry.size or 0), check_on_disk(task, record, verify=False)
                )
            console.print(table)
            outcomes = the_plan.unpublished
            console.print(f"{len(the_plan.tasks)} files, {human_bytes(the_plan.total_bytes)} in all")
        for o in outcomes:
            if o.status != "ok":
                console.print(f"{o.status}: {o.path}: {o.message}", markup=False)
        if verify_only:
            console.print(
                f"{sum(o.status == 'ok' for o in outcomes)} ok, {len([o for o in outcomes if o.status != 'ok'])} not"
            )
        if any(o.status in ("missing", "corrupt", "unpublished") for o in outcomes):
            raise click.exceptions.Exit(1)
        return
    progress = progress_bytes()
    overall: list[Any] = []
    files: dict[str, Any] = {}

    def on_start(the_plan: Any, needed: int) -> None:
        progress.start()
        overall.append(progress.add_task("all files", total=needed or None))

    def on_bytes(task: Any, done: int) -> None:
        key = task.entry.path
        if key not in files:
            files[key] = [progress.add_task(f"  {key}", total=task.entry.size), 0]
        tid, last = files[key]
        progress.update(tid, completed=done)
        progress.advance(overall[0], done - last)
        files[key][1] = done

    def on_outcome(task: Any, outcome: Any) -> None:
        bar = files.pop(outcome.path, None)
        if bar is not None:
            progress.remove_task(bar[0])

    try:
        summary = run_download(
            dataset,
            dest,
            mirror=mirror,
            sequences=sequences,
            split=split,
            jobs=jobs,
            on_start=on_start,
            on_bytes=on_bytes,
            on_outcome=on_outcome,
        )
    finally:
        stop(progress)
    got = summary.count("downloaded", "resumed")
    console.print(
        f"downloaded {got} ({summary.count('resumed')} resumed), skipped {summary.count('skipped')} "
        f"(present and verified), failed {len(summary.failed)}"
    )
    for o in summary.failed:
        stderr.print(f"error: {o.path}: {o.message}", markup=False, highlight=False, soft_wrap=True)
    if summary.failed:
        raise click.exceptions.Exit(1)


@app.group()
def manifest() -> None:
    """Dataset manifests: build one for a directory of files (to host a mirror)."""


@manifest.command("build")
@click.argument("directory", type=click.Path(path_type=Path))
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
    from ..catalogue import build_manifest, write_manifest

    def warn(message: str) -> None:
        stderr.print(f"warning: {message}", markup=False, highlight=False, soft_wrap=True)

    built = build_manifest(directory, base_url, dataset_name, on_warning=warn)
    try:
        write_manifest(built, directory / "manifest.json")
    except OSError as exc:
        raise OutputError(f"{directory / 'manifest.json'}: cannot write ({exc.strerror or exc})") from None
    files = [f for s in built.sequences for f in s.files]
    click.echo(
        f"wrote {directory / 'manifest.json'}: {len(built.sequences)} sequences, {len(files)} files, "
        f"{human_bytes(sum(f.size or 0 for f in files))}"
    )
