"""A run directory: everything one training run made, self-describing.

::

    RUN_DIR/
      run.json                  the model, its full config, the toolkit and torch versions,
                                the seed, the device and CPU threads, and each data file with
                                its sha256 and role
      history.csv               one row per finished epoch: losses, learning rate, time, where it went
      checkpoints/epoch-NNNN.pt weights, optimizer and schedule after epoch NNNN (the last few kept)
      predictions/SPLIT/, evaluation/SPLIT/ written by ``evaluate``; model.onnx by ``export --onnx``

A checkpoint is written whole or not at all (a temporary file, then a rename), so a run
stopped at any moment resumes from its last finished epoch.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import torch

from .. import __version__, interrupt
from ..atomic import fsync_directory, partial_path, remove_orphans, write_atomically
from ..checksums import sha256
from ..errors import DataError, UsageError
from .config import TrainingConfig
from .models import ModelKind, model_kind

RUN_FILE = "run.json"
HISTORY_FILE = "history.csv"
CHECKPOINTS = "checkpoints"
RUN_FORMAT = "marslgpr-run"
RUN_VERSION = 1
_CHECKPOINT = re.compile(r"^epoch-(\d{4,})\.pt$")


@dataclass(frozen=True)
class EpochRecord:
    """One finished epoch, as ``history.csv`` holds it."""

    epoch: int
    train_loss: float
    val_loss: float | None
    learning_rate: float
    """At the end of the epoch."""
    seconds: float
    windows_per_s: float
    data_s: float
    """Of ``seconds``: waiting for batches (the loader, the augmentations)."""
    forward_s: float
    backward_s: float
    """The backward pass and the optimizer's step."""


@dataclass(frozen=True)
class DataFile:
    """A converted sequence a run trained or validated on."""

    sequence: str
    file: str
    sha256: str
    role: str
    """``train`` or ``val``."""


@dataclass
class Run:
    """An open run directory."""

    path: Path
    kind: ModelKind
    config: TrainingConfig
    record: dict[str, Any]
    """run.json as read."""
    history: list[EpochRecord] = field(default_factory=list)

    @property
    def checkpoints(self) -> Path:
        return self.path / CHECKPOINTS

    @property
    def cpu_threads(self) -> int | None:
        """The CPU threads a run on the CPU started with (None: on a GPU, or a run.json from
        before they were recorded): its bits are the same only at as many."""
        threads = self.record.get("threads")
        on_cpu = self.record.get("device") == "cpu"
        return threads if on_cpu and isinstance(threads, int) and threads >= 1 else None

    def remove_orphans(self) -> None:
        """Remove checkpoints a killed run left half-written (``atomic.remove_orphans``)."""
        if self.checkpoints.is_dir():
            remove_orphans(self.checkpoints)

    def checkpoint_path(self, epoch: int) -> Path:
        return self.checkpoints / f"epoch-{epoch:04d}.pt"

    def finished_epochs(self) -> list[int]:
        """Epochs with a checkpoint on disk, in order."""
        if not self.checkpoints.is_dir():
            return []
        found = (_CHECKPOINT.match(p.name) for p in self.checkpoints.iterdir())
        return sorted(int(m[1]) for m in found if m)

    def last_epoch(self) -> int:
        """The last epoch with a checkpoint; 0 before the first."""
        epochs = self.finished_epochs()
        return epochs[-1] if epochs else 0

    def save_checkpoint(self, epoch: int, state: Mapping[str, Any], keep: int | None) -> Path:
        """Write epoch ``epoch``'s checkpoint whole, with the history so far, then drop all but the
        last ``keep`` (None: keep every one)."""
        self.checkpoints.mkdir(exist_ok=True)
        target = self.checkpoint_path(epoch)
        tmp = partial_path(target)
        with interrupt.deferred():  # a Ctrl-C here takes effect once the checkpoint is whole
            try:
                with tmp.open("wb") as f:
                    torch.save({**state, "epoch": epoch, "config": self.config.to_dict(), "model": self.kind.name}, f)
                    f.flush()
                    os.fsync(f.fileno())  # on disk before the rename makes it the checkpoint
                os.replace(tmp, target)
            except BaseException:
                tmp.unlink(missing_ok=True)
                raise
            fsync_directory(self.checkpoints)
            write_atomically(self.path / HISTORY_FILE, history_csv(self.history).encode())
            if keep is not None:
                for old in self.finished_epochs()[:-keep]:
                    self.checkpoint_path(old).unlink(missing_ok=True)
        return target

    def load_checkpoint(self, epoch: int | None = None) -> dict[str, Any]:
        """The checkpoint of ``epoch`` (default: the last), as saved."""
        epoch = self.last_epoch() if epoch is None else epoch
        path = self.checkpoint_path(epoch)
        if not path.is_file():
            have = ", ".join(map(str, self.finished_epochs())) or "none"
            raise DataError(
                f"{self.path}: no checkpoint of epoch {epoch} (the run has: {have}); it was not trained yet, or "
                "--keep-checkpoints removed it"
            )
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise DataError(f"{path}: not a readable checkpoint ({exc}); remove it and resume") from None
        # Compared as configs, not tables: a field added to the config since keeps its default.
        if state.get("model") != self.kind.name or self.kind.configure(state.get("config")) != self.config:
            raise DataError(f"{path}: the checkpoint is of another model or config than {self.path / RUN_FILE}")
        return state


def history_csv(history: Sequence[EpochRecord]) -> str:
    out = io.StringIO()
    names = list(EpochRecord.__dataclass_fields__)
    writer = csv.DictWriter(out, fieldnames=names, lineterminator="\n")
    writer.writeheader()
    for record in history:
        writer.writerow({k: "" if v is None else v for k, v in asdict(record).items()})
    return out.getvalue()


def create_run(
    path: Path,
    kind: ModelKind,
    config: TrainingConfig,
    files: Sequence[tuple[str, Path, str]],
    device: str,
    data_root: str,
) -> Run:
    """Start run directory ``path`` (new or empty): run.json with the data files ``(sequence,
    file, role)`` and their sha256."""
    if kind.module == "__main__":
        raise UsageError(
            f"{kind.title}: its classes live in __main__, which no later process can import; "
            "put the model in a module of its own and name that module in its ModelKind"
        )
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise UsageError(f"{path}: exists and is not an empty directory; give a new --out, or --resume this run")
    record = {
        "format": RUN_FORMAT,
        "version": RUN_VERSION,
        "model": kind.name,
        "title": kind.title,
        "kind": asdict(kind),
        "config": config.to_dict(),
        "seed": config.seed,
        "toolkit": __version__,
        "torch": torch.__version__,
        "device": device,
        "threads": torch.get_num_threads(),  # sums split over threads round differently
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "data": {
            "root": data_root,
            "files": [asdict(DataFile(name, str(file), sha256(file), role)) for name, file, role in files],
        },
    }
    path.mkdir(parents=True, exist_ok=True)
    write_atomically(path / RUN_FILE, (json.dumps(record, indent=2) + "\n").encode())
    return Run(path, kind, config, record)


def open_run(path: Path) -> Run:
    """The run in directory ``path``, with its history; ``DataError`` naming what is wrong."""
    run_file = Path(path) / RUN_FILE
    if not run_file.is_file():
        raise UsageError(f"{path}: not a run directory (no {RUN_FILE}); train one with `marslgpr-data train`")
    try:
        record = json.loads(run_file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{run_file}: not readable as JSON ({exc})") from None
    if not isinstance(record, dict) or record.get("format") != RUN_FORMAT:
        raise DataError(f"{run_file}: not a marslgpr-data run record")
    if record.get("version") != RUN_VERSION:
        raise DataError(f"{run_file}: run format {record.get('version')!r}; this toolkit reads {RUN_VERSION}")
    kind = _kind_of(record, run_file)
    config = kind.configure(record.get("config"))
    run = Run(Path(path), kind, config, record)
    history_file = run.path / HISTORY_FILE
    if history_file.is_file():
        run.history = read_history(history_file)
    return run


def _kind_of(record: dict[str, Any], run_file: Path) -> ModelKind:
    """The model a run trained: one of ``MODELS``, or a user's, by where its classes live."""
    entry = record.get("kind")
    if isinstance(entry, dict):
        try:
            kind = ModelKind(**entry)
            kind.config_class, kind.model_class  # noqa: B018  (imported now, to fail here if gone)
        except (TypeError, ImportError, AttributeError) as exc:
            raise DataError(f"{run_file}: its model {entry} cannot be imported here ({exc})") from None
        return kind
    return model_kind(str(record.get("model")))


def read_history(path: Path) -> list[EpochRecord]:
    try:
        rows = list(csv.DictReader(io.StringIO(path.read_text())))
        return [
            EpochRecord(
                epoch=int(row["epoch"]),
                **{
                    k: (None if row[k] == "" else float(row[k]))
                    for k in EpochRecord.__dataclass_fields__
                    if k != "epoch"
                },
            )
            for row in rows
        ]
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise DataError(f"{path}: not a readable history ({exc})") from None
