"""Convert many sequences: skip what is up to date, run the rest in processes or on Dask.

``convert`` is the library function behind ``marslgpr-data convert``. One failing sequence
never stops the others: its error is returned in its result and nothing of it is written.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from .. import interrupt
from ..atomic import directory_lock, partial_path, remove_orphans
from ..bags.formats import SOURCE_PREFERENCE
from ..bags.reader import READERS
from ..catalogue import Catalogue
from ..errors import DataError, MarsLGPRError, ParameterError, UnreachableError, UsageError
from ..h5.schema import SequenceFile
from ..h5.validate import check_sidecar
from ..h5.writer import DESTINATION_LOCK
from ..topics import TopicMap, default_topics_path, load_topics
from .cmu import CmuGprSource
from .identity import rereader
from .jobs import ConvertJob, ConvertResult, ConvertStatus, provenance
from .params import ConvertParams
from .raw import LogSource
from .sources import find_sequences
from .workers import die_with_parent

OnProgress = Callable[[str, int, int], None]
"""(sequence, messages read, messages in total)."""
OnResult = Callable[[ConvertResult], None]
OnPlan = Callable[[list[ConvertJob]], None]
LOCK_NAME = DESTINATION_LOCK
"""The lock file a conversion holds in its destination."""


def stale_reasons(job: ConvertJob) -> list[str]:
    """Why ``job.output`` must be converted (again); empty when it is up to date: it exists, is
    valid, and was made from the same sources (a source only touched, with the same identity,
    is the same: see ``Source.change``), parameters, topics, format and catalogue entry."""
    if not job.output.is_file():
        return ["no output yet"]
    try:
        with SequenceFile(job.output) as f:  # an older version reads in today's terms; a newer is refused
            recorded = f.provenance
        changed = recorded.differences(provenance(job), reread=rereader(job.source, job.topics))
    except DataError as exc:
        return [f"the output cannot be read ({exc})"]
    except OSError as exc:
        return [f"a source cannot be read ({exc.strerror or exc})"]
    if changed:
        return [f"{', '.join(changed)} changed since it was converted"]
    # The file was fully verified before its .sha256 was written: the same bytes are still valid.
    return check_sidecar(job.output)


def is_up_to_date(job: ConvertJob) -> bool:
    return not stale_reasons(job)


def dataset_topics(dataset: str) -> TopicMap:
    """The shipped rig description of a dataset (``manifests/topics/<dataset>.toml``)."""
    path = default_topics_path().with_name(f"{dataset}.toml")
    if not path.is_file():
        known = sorted(p.stem for p in path.parent.glob("*.toml"))
        raise ParameterError("dataset", f"has no shipped description {dataset!r}; known: {', '.join(known)}")
    return load_topics(path)


def _descriptions(topics: TopicMap | None) -> Callable[[LogSource], TopicMap]:
    """The rig description of each source: the one given, else the shipped one of its log
    format (MarsLGPR's for bags, CMU-GPR's for CMU-GPR folders)."""
    cache: dict[str, TopicMap] = {}

    def of(source: LogSource) -> TopicMap:
        log_format = "cmu-gpr" if isinstance(source, CmuGprSource) else "ros"
        if topics is not None:
            if topics.log_format != log_format:
                raise UsageError(
                    f"{topics.source} describes {topics.log_format} logs, but {source.describe()} is not one; "
                    "give a description of its kind (--topics), or none for the shipped one"
                )
            return topics
        if log_format not in cache:
            cache[log_format] = load_topics(default_topics_path(log_format))
        return cache[log_format]

    return of


def plan_jobs(
    src: Path,
    dest: Path,
    *,
    topics: TopicMap | None,
    params: ConvertParams,
    sequences: Sequence[str] | None = None,
    fmt: str | None = None,
    checksums: bool = False,
    allow_partial: bool = False,
    reader: str = "auto",
) -> list[ConvertJob]:
    """One job per sequence of ``src``; ``topics`` None takes the shipped description of each
    sequence's log format."""
    if fmt is not None and fmt not in SOURCE_PREFERENCE:
        raise ParameterError("fmt", f"must be one of {', '.join(SOURCE_PREFERENCE)}, not {fmt!r}")
    describe = _descriptions(topics)
    ros_topics = topics if topics is not None and topics.log_format == "ros" else None
    found = find_sequences(src, ros_topics or load_topics(), list(sequences) if sequences else None)
    chosen = [seq for seq in found if fmt is None or fmt in seq.sources] if not sequences else found
    if not chosen:
        raise UsageError(f"{src}: no sequence has a {fmt} log")
    catalogues: dict[str, Catalogue] = {}
    jobs = []
    for seq in chosen:
        source = seq.pick(fmt, topics.log_format if topics is not None else None)
        rig = describe(source)
        catalogue = catalogues.setdefault(rig.name, Catalogue.around(src, rig.name))
        dataset, split = catalogue.describe(seq.name)
        output = dest / f"{seq.name}.h5"
        jobs.append(ConvertJob(seq.name, source, output, params, rig, dataset, split, checksums, allow_partial, reader))
    return jobs


def _check_destination(dest: Path) -> None:
    if dest.exists() and not dest.is_dir():
        raise UsageError(f"{dest}: is a file; give convert a directory to write the HDF5 files into")
    try:
        dest.mkdir(parents=True, exist_ok=True)
        probe = partial_path(dest / "write-test")  # per process: two runs never share it
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"{dest}: cannot write here ({exc.strerror or exc}); pick a writable destination") from None


def _run_one(job: ConvertJob, progress: Any = None) -> ConvertResult:
    """Convert one job; never raises for bad input, returns a failed result instead."""
    start = time.perf_counter()

    def report(done: int, total: int) -> None:
        if progress is not None:
            progress.put((job.name, done, total))

    from .sequence import convert_sequence  # numpy, scipy, h5py: only where work is done

    try:
        return convert_sequence(job, report)
    except MarsLGPRError as exc:
        message = str(exc)
    except Exception as exc:  # a bag the checks above did not foresee: fail this sequence, not the run
        message = f"{job.source.describe()}: unexpected {type(exc).__name__} ({exc}); please report it with the log"
    return ConvertResult(
        job.name, ConvertStatus.FAILED, job.output, message=message, seconds=time.perf_counter() - start
    )


_worker_progress: Any = None
"""In a pool worker: the queue that carries progress to the parent."""


def _init_worker(updates: Any, parent_pid: int) -> None:
    """Pool worker set-up: leave Ctrl-C to the parent, and never outlive it."""
    global _worker_progress
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    _worker_progress = updates
    die_with_parent(parent_pid)


def _run_in_worker(job: ConvertJob) -> ConvertResult:
    return _run_one(job, _worker_progress)


def _collect(future: Any, job: ConvertJob) -> ConvertResult:
    """The result of a worker, or a failed result if the worker itself died."""
    try:
        return future.result()
    except Exception as exc:
        return ConvertResult(
            job.name,
            ConvertStatus.FAILED,
            job.output,
            message=f"{job.name}: the worker failed ({type(exc).__name__}: {exc})",
        )


def _drain(updates: Any, on_progress: OnProgress | None, stop: threading.Event) -> None:
    while not stop.is_set() or not updates.empty():
        try:
            name, done, total = updates.get(timeout=0.1)
        except (queue.Empty, EOFError, OSError):
            continue
        if on_progress is not None:
            on_progress(name, done, total)


def convert(
    src: str | Path,
    dest: str | Path,
    *,
    topics: TopicMap | str | Path | None = None,
    dataset: str | None = None,
    params: ConvertParams | None = None,
    sequences: Sequence[str] | None = None,
    fmt: str | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    overwrite: bool = False,
    on_progress: OnProgress | None = None,
    on_result: OnResult | None = None,
    on_plan: OnPlan | None = None,
    scheduler_timeout_s: float = 10.0,
    checksums: bool = False,
    allow_partial: bool = False,
    reader: str = "auto",
) -> list[ConvertResult]:
    """Convert every sequence of ``src`` into ``dest/<sequence>.h5``; return one result each.

    ``topics`` is the rig's description (a ``TopicMap`` or a TOML file); without it,
    ``dataset`` names a shipped one (``marslgpr``, ``cmu-gpr``), and without either each
    sequence gets the shipped description of its log format.

    One run at a time writes into ``dest`` (a lock; another run gets ``BusyError``), and the
    unfinished files of a run that was killed are removed first. Ctrl-C (``KeyboardInterrupt``)
    stops the workers and removes what they had half-written before it propagates.

    ``checksums`` hashes every source byte (see ``ConvertJob.checksums``); ``reader`` picks how
    a bag is read (``auto``: through its index where it can be; ``library``: rosbags' reader).
    """
    src, dest = Path(src), Path(dest)
    if reader not in READERS:
        raise ParameterError("reader", f"must be one of {', '.join(READERS)}, not {reader!r}")
    if topics is not None:
        topic_map: TopicMap | None = topics if isinstance(topics, TopicMap) else load_topics(topics)
    else:
        topic_map = dataset_topics(dataset) if dataset is not None else None
    params = params or ConvertParams()
    if workers < 1:
        raise ParameterError("workers", f"must be at least 1, not {workers}")
    jobs = plan_jobs(
        src,
        dest,
        topics=topic_map,
        params=params,
        sequences=sequences,
        fmt=fmt,
        checksums=checksums,
        allow_partial=allow_partial,
        reader=reader,
    )
    _check_destination(dest)
    with directory_lock(dest, LOCK_NAME, "convert"), _orphans_removed(dest, local=scheduler is None):
        client = _connect(scheduler, scheduler_timeout_s) if scheduler is not None else None
        if on_plan is not None:
            on_plan(jobs)
        results: list[ConvertResult] = []

        def finish(result: ConvertResult) -> None:
            results.append(result)
            if on_result is not None:
                on_result(result)

        todo = []
        for job in jobs:
            if not overwrite and is_up_to_date(job):
                finish(ConvertResult(job.name, ConvertStatus.SKIPPED, job.output, message="up to date"))
            else:
                todo.append(job)
        if client is not None:
            with client:
                _run_on_dask(client, todo, finish)
        elif workers == 1 or len(todo) <= 1:
            for job in todo:
                interrupt.checkpoint()
                finish(_run_one(job, _Direct(on_progress)))
        else:
            _run_in_processes(todo, workers, on_progress, finish)
    order = {job.name: i for i, job in enumerate(jobs)}
    return sorted(results, key=lambda r: order[r.name])


@contextlib.contextmanager
def _orphans_removed(dest: Path, local: bool) -> Iterator[None]:
    """Remove unfinished files whose writer is gone, before the run and after it (whatever ends it:
    a worker killed on Ctrl-C, or one that died). Only for local runs: a Dask worker's pid means
    nothing on this host."""
    if local:
        remove_orphans(dest)
    try:
        yield
    finally:
        if local:
            remove_orphans(dest)


class _Direct:
    """Progress sink for in-process conversion: calls straight through."""

    def __init__(self, on_progress: OnProgress | None) -> None:
        self.on_progress = on_progress

    def put(self, update: tuple[str, int, int]) -> None:
        if self.on_progress is not None:
            self.on_progress(*update)


def _run_in_processes(jobs: list[ConvertJob], workers: int, on_progress: OnProgress | None, finish: OnResult) -> None:
    """One process per sequence, ``workers`` at a time.

    The workers are started with SIGINT blocked, then ignore it: Ctrl-C reaches the parent
    alone, which stops them and removes what they had half-written. Progress comes back over
    a plain multiprocessing queue (no manager process to outlive anyone).
    """
    context = multiprocessing.get_context("spawn")
    updates = context.Queue()
    stop = threading.Event()
    drainer = threading.Thread(target=_drain, args=(updates, on_progress, stop), daemon=True)
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init_worker, initargs=(updates, os.getpid())
    )
    futures: dict[Future[ConvertResult], ConvertJob] = {}
    finished = False
    try:
        drainer.start()
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:  # workers start on submit and inherit the mask: none sees a Ctrl-C meant for the parent
            futures = {pool.submit(_run_in_worker, job): job for job in jobs}
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        for future in as_completed(futures):
            finish(_collect(future, futures[future]))
        finished = True
    finally:
        if not finished:
            _stop_workers(pool)
        pool.shutdown(wait=finished, cancel_futures=True)
        stop.set()
        drainer.join()
        updates.close()


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Kill the pool's workers and wait until they are gone (their files are orphans then)."""
    # ProcessPoolExecutor has no public way to stop running tasks before Python 3.14
    # (terminate_workers); its worker processes are in ``_processes``.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        process.kill()
    for process in processes:
        process.join(timeout=5)


def _connect(address: str, timeout_s: float) -> Any:
    try:
        from distributed import Client
    except ImportError:
        raise UsageError("a Dask scheduler needs Dask: pip install 'marslgpr-data[dask]'") from None
    if "://" not in address:
        raise ParameterError("scheduler", f"must be an address like tcp://HOST:PORT, not {address!r}")
    try:
        return Client(address, timeout=f"{timeout_s}s")
    except (OSError, ValueError, TypeError) as exc:
        raise UnreachableError(f"cannot reach the Dask scheduler at {address} ({exc}); is it running?") from None


def _run_on_dask(client: Any, jobs: list[ConvertJob], finish: OnResult) -> None:
    """One task per sequence on an existing Dask cluster; tasks get paths, not data."""
    from distributed import as_completed as dask_completed

    futures = {client.submit(_run_one, job, key=f"convert-{job.name}", pure=False): job for job in jobs}
    try:
        for future in dask_completed(list(futures)):
            finish(_collect(future, futures[future]))
    except BaseException:
        client.cancel(list(futures), force=True)
        raise
