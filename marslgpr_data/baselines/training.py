"""One training loop for every displacement model: ``train`` a baseline into a run directory.

It uses only the public API a user's own model would (``MarsLGPRDataModule`` for the splits,
``SequenceDataset`` for the windows). Every epoch ends in a checkpoint; ``resume=True``
continues a stopped run from its last one and gives, on the CPU at the same number of threads,
bit for bit the weights an uninterrupted run would: each epoch's shuffling, dropout and
augmentations are seeded from the config's seed and the epoch's number, never from what ran
before.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F
from torch.utils.data import DataLoader

from .. import interrupt
from ..checksums import sha256
from ..datasets import MarsLGPRDataModule, SequenceDataset, collate_windows
from ..datasets.sequence_dataset import Root
from ..errors import DataError, ParameterError, UsageError
from ..h5 import open_sequence
from ..words import plural
from .config import TrainingConfig
from .models import ModelKind, model_kind
from .runs import EpochRecord, Run, create_run, open_run

CACHE_LIMIT_BYTES = 2 << 30
"""Filtered windows are cached (``SequenceDataset(cache_filtered=True)``) while the training
windows fit in this much memory; beyond, each batch is filtered as it is drawn (Wick.*'s windows
of 202 traces)."""


@dataclass(frozen=True)
class StepProgress:
    """What a progress display shows after each training step."""

    epoch: int
    epochs: int
    step: int
    steps: int
    loss: float
    """Mean training loss of the epoch so far."""
    learning_rate: float
    windows_per_s: float


def resolve_device(device: str) -> torch.device:
    """``auto``: CUDA when there is a GPU, else the CPU; or ``cpu``, ``cuda``, ``cuda:N``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        chosen = torch.device(device)
    except (RuntimeError, TypeError):
        raise ParameterError("device", f"must be auto, cpu or cuda, not {device!r}") from None
    if chosen.type == "cuda" and not torch.cuda.is_available():
        raise ParameterError("device", "is cuda, but torch sees no GPU here; use --device auto or cpu")
    if chosen.type not in ("cpu", "cuda"):
        raise ParameterError("device", f"must be auto, cpu or cuda, not {device!r}")
    return chosen


def lr_factor(config: TrainingConfig, step: int, total_steps: int) -> float:
    """The learning rate at ``step`` (of ``total_steps``) over ``config.learning_rate``: a linear
    warm-up from 0 over ``lr_warmup_steps``, then the schedule (linear to ``lr_end_factor``, or
    constant)."""
    warmup = config.lr_warmup_steps
    if step < warmup:
        return (step + 1) / warmup
    if config.lr_schedule != "linear":
        return 1.0
    decay = max(total_steps - warmup, 1)
    return 1.0 - (1.0 - config.lr_end_factor) * min(step - warmup, decay) / decay


RANDOM_STREAMS = ("shuffle", "dropout", "augment")
"""What an epoch draws at random, each from a seed of its own."""


def epoch_seed(seed: int, epoch: int, stream: str) -> int:
    """The seed of epoch ``epoch``'s draws of ``stream`` (one of ``RANDOM_STREAMS``): independent
    of every other epoch's and stream's (numpy's ``SeedSequence`` over all three)."""
    entropy = [seed, epoch, RANDOM_STREAMS.index(stream)]
    return int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0] >> np.uint64(1))


def window_target(step_displacement: Tensor, span: int, direction: str) -> Tensor:
    """The displacement over the last ``span`` steps of each window, from ``step_displacement``
    ``(batch, window)`` (entry 0 is 0, entry j the step to trace j); its size with
    ``direction="magnitude"``."""
    target = step_displacement[:, -span:].sum(dim=-1)
    return target.abs() if direction == "magnitude" else target


def augment(bscan: Tensor, steps: Tensor, config: TrainingConfig, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """Physically honest augmentations of a training batch (each off at 0), on the batch's device:
    windows reversed in time with their steps (the same ground driven backwards), white noise and
    a gain relative to each window, and a shift along two-way time (time-zero jitter)."""
    n, _, samples = bscan.shape
    device = bscan.device

    def draw(*shape: int) -> Tensor:
        return torch.randn(*shape, generator=generator).to(device)

    if config.augment_reverse > 0:
        flip = (torch.rand(n, generator=generator) < config.augment_reverse).to(device)
        # Driven backwards, the trace order reverses and so do the steps between them, negated:
        # step j of the reversed window is minus step (window - j) of the original.
        reversed_steps = torch.cat([torch.zeros_like(steps[:, :1]), -steps[:, 1:].flip(1)], dim=1)
        bscan = torch.where(flip[:, None, None], bscan.flip(1), bscan)
        steps = torch.where(flip[:, None], reversed_steps, steps)
    if config.augment_gain > 0:
        bscan = bscan * torch.exp(draw(n, 1, 1) * config.augment_gain)
    if config.augment_noise > 0:
        scale = bscan.std(dim=(1, 2), keepdim=True)
        bscan = bscan + draw(*bscan.shape) * scale * config.augment_noise
    if config.augment_shift > 0:
        shift = torch.randint(-config.augment_shift, config.augment_shift + 1, (n, 1, 1), generator=generator)
        where = (torch.arange(samples)[None, None, :] - shift).clamp(0, samples - 1).to(device)
        bscan = torch.gather(bscan, 2, where.expand_as(bscan))
    return bscan, steps


def loss_of(model: nn.Module, bscan: Tensor, target: Tensor) -> Tensor:
    """The config's loss: MSE, or the Gaussian negative log-likelihood of a heteroscedastic model."""
    out = model(bscan)
    if isinstance(out, tuple):
        # Written out rather than F.gaussian_nll_loss, which clamps the variance at 1e-6 (a
        # standard deviation of 1 mm, the scale of the errors here) and takes the gradient at
        # the clamp, so that smaller variances drift to zero unchecked.
        mean, log_var = out
        return 0.5 * (log_var + (target - mean).square() * torch.exp(-log_var) + math.log(2 * math.pi)).mean()
    return F.mse_loss(out, target)


def train(
    data: Root,
    out: str | Path,
    model: str | ModelKind = "gprformer",
    config: TrainingConfig | None = None,
    *,
    device: str = "auto",
    resume: bool = False,
    keep_checkpoints: int | None = 2,
    num_workers: int = 0,
    on_step: Callable[[StepProgress], None] | None = None,
    on_epoch: Callable[[EpochRecord], None] | None = None,
) -> Run:
    """Train ``model`` (a baseline's name) on the train split of the converted sequences ``data``
    into the run directory ``out``, and return the run.

    ``config`` defaults to the model's (the paper's); its ``samples`` is taken from the data.
    Validation sequences are held out of the train split by ``config.val_sequences`` (seeded).
    With ``resume``, ``out`` must hold a run of the same model (and, when given, the same config):
    training goes on after its last checkpoint. ``keep_checkpoints`` is how many of the last
    epochs' checkpoints stay on disk (None: all).
    """
    kind = model if isinstance(model, ModelKind) else model_kind(model)
    out = Path(out)
    chosen = resolve_device(device)
    if keep_checkpoints is not None and keep_checkpoints < 1:
        raise ParameterError("keep_checkpoints", f"must be at least 1 (or None: all), not {keep_checkpoints}")
    if resume:
        run = open_run(out)
        run.remove_orphans()
        if run.kind.name != kind.name:
            raise UsageError(f"{out}: holds a {run.kind.title} run, not {kind.title}; give the run's model")
        if config is not None:
            given, had = dataclasses.replace(config, samples=run.config.samples).to_dict(), run.config.to_dict()
            changed = [f"{k}={had[k]!r} (not {given[k]!r})" for k in had if given[k] != had[k]]
            if changed:
                raise UsageError(
                    f"{out}: was trained with {', '.join(changed)}; a resumed run keeps its config "
                    "(the schedule depends on it): resume without changing it, or start a new run"
                )
        config = run.config
    else:
        config = kind.configure() if config is None else config
        if not isinstance(config, kind.config_class):
            raise ParameterError("config", f"must be a {kind.config_class.__name__}, not {type(config).__name__}")

    dm = MarsLGPRDataModule(
        data,
        batch_size=config.batch_size,
        window=config.window,
        val_sequences=config.val_sequences,
        seed=config.seed,
        filters=config.filters,
    )
    dm.setup("fit")  # the DataModule's split of the train split (its loaders are not used: one is made below)
    train_ds, val_ds = dm.train, dm.val
    assert train_ds is not None
    if not len(train_ds):
        raise DataError(f"{data}: the training sequences hold no window of {config.window} traces")
    for ds in (train_ds, val_ds):
        if ds is not None and len(ds) * config.window * ds.samples * 4 > CACHE_LIMIT_BYTES:
            ds.cache_filtered = False
    files = [(n, p, "train") for n, p in zip(train_ds.sequences, train_ds.paths, strict=True)]
    if val_ds is not None:
        files += [(n, p, "val") for n, p in zip(val_ds.sequences, val_ds.paths, strict=True)]
    if not resume:
        config = dataclasses.replace(config, samples=train_ds.samples)
        run = create_run(out, kind, config, files, str(chosen), str(data))
    else:
        check_same_data(run, files)
        if chosen.type == "cpu":
            warn_other_threads(run)

    if config.direction == "magnitude":
        _require_wheels(files)
    with torch.random.fork_rng(devices=[]):  # a user's model that does not seed itself is seeded too
        torch.manual_seed(config.seed)
        net = kind.build(config).to(chosen)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    steps_per_epoch = math.ceil(len(train_ds) / config.batch_size)
    total_steps = steps_per_epoch * config.epochs
    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: lr_factor(config, step, total_steps))
    first = run.last_epoch() + 1
    if first > 1:
        state = run.load_checkpoint()
        net.load_state_dict(state["model_state"])
        optimizer.load_state_dict(state["optimizer"])
        schedule.load_state_dict(state["schedule"])
        run.history = [EpochRecord(**record) for record in state["history"]]

    shuffle = torch.Generator()
    loader = DataLoader(
        train_ds,
        batch_size=config.batch_size,
        shuffle=True,
        generator=shuffle,  # reseeded each epoch: the sampler draws its order from it at each iter()
        num_workers=num_workers,
        persistent_workers=num_workers > 0,  # workers keep their filtered windows from epoch to epoch
        collate_fn=collate_windows,
    )
    for epoch in range(first, config.epochs + 1):
        shuffle.manual_seed(epoch_seed(config.seed, epoch, "shuffle"))
        record = _epoch(net, loader, val_ds, config, optimizer, schedule, epoch, chosen, on_step)
        run.history.append(record)
        state = {
            "model_state": net.state_dict(),
            "optimizer": optimizer.state_dict(),
            "schedule": schedule.state_dict(),
            "history": [dataclasses.asdict(r) for r in run.history],
        }
        run.save_checkpoint(epoch, state, keep_checkpoints)
        if on_epoch is not None:
            on_epoch(record)
    return run


def _require_wheels(files: list[tuple[str, Path, str]]) -> None:
    """A magnitude model takes its sign from the encoders: every file needs them."""
    for _, path, _ in files:
        with open_sequence(path) as f:
            if "wheels" not in f.streams:
                raise DataError(
                    f'{path}: has no wheel encoders, which a magnitude model (direction = "magnitude") takes '
                    "its sign from; train a signed model on this data"
                )


def check_same_data(run: Run, files: list[tuple[str, Path, str]]) -> None:
    """Refuse to resume ``run`` on other data than it started on: other sequences, other roles
    (the validation draw), or a file converted again (its sha256)."""
    recorded = {f["sequence"]: (f["role"], f["sha256"]) for f in run.record["data"]["files"]}
    now = {name: role for name, _, role in files}
    if set(now.items()) != {(name, role) for name, (role, _) in recorded.items()}:
        raise UsageError(
            f"{run.path}: was trained on other sequences (or another validation draw) than the data given now; "
            "give the same data, or start a new run"
        )
    changed = [name for name, path, _ in files if sha256(path) != recorded[name][1]]
    if changed:
        raise UsageError(
            f"{run.path}: the data changed since the run started ({', '.join(changed)} converted again); "
            "start a new run"
        )


def warn_other_threads(run: Run) -> None:
    """Warn when ``run`` goes on at another number of CPU threads than it started with: it
    trains as well, but not bit for bit as an uninterrupted run (a sum split over other threads
    rounds differently, and each step starts from the last one's rounding)."""
    started, now = run.cpu_threads, torch.get_num_threads()
    if started is not None and started != now:
        warnings.warn(
            f"{run.path}: started at {plural(started, 'CPU thread')}, resumed at {now}: it will not be bit for bit "
            f"an uninterrupted run; resume with `--threads {started}` (torch.set_num_threads({started})) for that",
            stacklevel=3,
        )


def _epoch(
    net: nn.Module,
    loader: DataLoader,
    val_ds: SequenceDataset | None,
    config: TrainingConfig,
    optimizer: torch.optim.Optimizer,
    schedule: torch.optim.lr_scheduler.LRScheduler,
    epoch: int,
    device: torch.device,
    on_step: Callable[[StepProgress], None] | None,
) -> EpochRecord:
    torch.manual_seed(epoch_seed(config.seed, epoch, "dropout"))
    augmentations = torch.Generator().manual_seed(epoch_seed(config.seed, epoch, "augment"))
    net.train()
    span = net.config.span
    sync = torch.cuda.synchronize if device.type == "cuda" else lambda: None
    started = time.perf_counter()
    data_s = forward_s = backward_s = 0.0
    total, windows = 0.0, 0
    batches = iter(loader)
    for step in range(1, len(loader) + 1):
        t0 = time.perf_counter()
        batch = next(batches)
        bscan = batch["bscan"].to(device, non_blocking=True)
        steps = batch["step_displacement"].to(device, non_blocking=True)
        bscan, steps = augment(bscan, steps, config, augmentations)
        target = window_target(steps, span, config.direction)
        sync()
        t1 = time.perf_counter()
        loss = loss_of(net, bscan, target)
        sync()
        t2 = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        sync()
        t3 = time.perf_counter()
        data_s, forward_s, backward_s = data_s + t1 - t0, forward_s + t2 - t1, backward_s + t3 - t2
        total += float(loss.detach()) * len(target)
        windows += len(target)
        if not math.isfinite(total):
            raise DataError(
                f"epoch {epoch}, step {step}: the loss is not finite; lower the learning rate or check the data"
            )
        if on_step is not None:
            on_step(
                StepProgress(
                    epoch,
                    config.epochs,
                    step,
                    len(loader),
                    total / windows,
                    optimizer.param_groups[0]["lr"],
                    windows / (t3 - started),
                )
            )
        interrupt.checkpoint()
    seconds = time.perf_counter() - started
    return EpochRecord(
        epoch=epoch,
        train_loss=total / windows,
        val_loss=evaluate_loss(net, val_ds, config, device) if val_ds is not None and len(val_ds) else None,
        learning_rate=optimizer.param_groups[0]["lr"],
        seconds=seconds,
        windows_per_s=windows / seconds,
        data_s=data_s,
        forward_s=forward_s,
        backward_s=backward_s,
    )


@torch.inference_mode()
def evaluate_loss(net: nn.Module, ds: SequenceDataset, config: TrainingConfig, device: torch.device) -> float:
    """The config's loss over every window of ``ds``, the model in eval mode (no augmentation)."""
    was_training = net.training
    net.eval()
    total, count = 0.0, 0
    for batch in DataLoader(ds, batch_size=max(config.batch_size, 256), collate_fn=collate_windows):
        target = window_target(batch["step_displacement"].to(device), net.config.span, config.direction)
        total += float(loss_of(net, batch["bscan"].to(device), target)) * len(target)
        count += len(target)
        interrupt.checkpoint()
    net.train(was_training)
    return total / count
