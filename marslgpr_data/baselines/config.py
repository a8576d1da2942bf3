"""``TrainingConfig``: what every baseline model's training shares, and how a config is read.

Each model's config (``GPRFormerConfig``, ``WickConfig``) is a frozen dataclass that extends
``TrainingConfig`` with the model's own fields, so one training loop serves them all and a run
records one flat table of names and values. ``from_dict`` checks a table (from a TOML or JSON
file, or ``to_dict``) against the fields' types, read from the annotations.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Literal, TypeVar

from ..errors import ConfigError, ParameterError
from ..sensors import is_number

OPTIMIZERS: tuple[str, ...] = ("adam",)
LR_SCHEDULES: tuple[str, ...] = ("linear", "constant")
LOSSES: tuple[str, ...] = ("mse", "gaussian_nll")
Direction = Literal["signed", "magnitude"]
DIRECTIONS: tuple[str, ...] = ("signed", "magnitude")

C = TypeVar("C", bound="TrainingConfig")


@dataclass(frozen=True)
class TrainingConfig:
    """The training of a displacement model: the optimizer, the schedule, the loss, the data's
    direction convention and the augmentations (all off by default: the paper trains without).

    Subclasses set ``NAME`` (for messages) and call ``super().__post_init__()`` first.
    """

    NAME: ClassVar[str] = "training"

    batch_size: int = 128
    optimizer: str = "adam"
    learning_rate: float = 1e-4
    lr_schedule: str = "linear"
    """``"linear"``: from ``learning_rate`` down to ``learning_rate * lr_end_factor`` over the
    epochs (the paper's linear scheduler); ``"constant"``."""
    lr_end_factor: float = 0.01
    """Where the linear schedule ends, as a fraction of ``learning_rate`` (*not in the paper*)."""
    lr_warmup_steps: int = 0
    """Steps of a linear warm-up from 0 to ``learning_rate`` before the schedule (*not in the
    paper*: 0; a transformer trained at a higher rate wants one)."""
    weight_decay: float = 0.0
    """Adam's L2 weight decay (*not in the paper*: 0)."""
    epochs: int = 100
    heteroscedastic: bool = False
    """The model also predicts the log-variance of the displacement (``forward`` returns
    ``(mean, log_var)``), trained with ``loss="gaussian_nll"`` (*not in the paper*, its future work)."""
    loss: str = "mse"
    """``"mse"`` (the paper's), or ``"gaussian_nll"`` for a heteroscedastic model (and only then)."""
    seed: int = 0
    """Seeds the weights' initialization, the validation draw and the training's shuffling."""
    filters: str | None = "paper"
    """The B-scan filter chain the data goes through (``SequenceDataset(filters=...)``): the
    paper's, or None for the paper's "no B-scan filter" ablation."""
    val_sequences: float = 0.15
    """Training sequences held out whole for validation: a fraction, or a whole number of them
    (``MarsLGPRDataModule(val_sequences=...)``); 0 for none."""
    direction: Direction = "signed"
    """``"signed"``: regress the signed displacement, as the paper does. ``"magnitude"``: regress
    its size and take the sign from the wheel encoders over the same window (a B-scan looks the
    same driven backwards, so the sign is not in the GPR; docs/baselines.md)."""
    augment_reverse: float = 0.0
    """Share of training windows whose traces are put in reverse order, with their steps (the
    same ground driven backwards); only with ``direction="magnitude"``, since the sign of the
    motion is not in the B-scan."""
    augment_noise: float = 0.0
    """Standard deviation of white noise added to a training window, relative to the window's own."""
    augment_gain: float = 0.0
    """Standard deviation of the log of a random gain a training window is multiplied by."""
    augment_shift: int = 0
    """Largest shift, in samples, of a training window along two-way time (time-zero jitter);
    the samples shifted in are the edge's."""

    def __post_init__(self) -> None:
        for name, least in (
            ("batch_size", 1),
            ("epochs", 1),
            ("seed", 0),
            ("augment_shift", 0),
            ("lr_warmup_steps", 0),
        ):
            value = getattr(self, name)
            if not _whole(value):
                raise ParameterError(name, f"must be a whole number, not {value!r}")
            if value < least:
                raise ParameterError(name, f"must be at least {least}, not {value}")
        for name in (
            "learning_rate",
            "lr_end_factor",
            "weight_decay",
            "val_sequences",
            "augment_noise",
            "augment_gain",
        ):
            value = getattr(self, name)
            if not is_number(value) or not math.isfinite(value):
                raise ParameterError(name, f"must be a finite number, not {value!r}")
        if not 0 <= self.augment_reverse <= 1:
            raise ParameterError("augment_reverse", f"must be a share in [0, 1], not {self.augment_reverse!r}")
        for name in ("weight_decay", "val_sequences", "augment_noise", "augment_gain"):
            if getattr(self, name) < 0:
                raise ParameterError(name, f"must be at least 0, not {getattr(self, name):g}")
        if self.optimizer not in OPTIMIZERS:
            raise ParameterError("optimizer", f"must be one of {', '.join(OPTIMIZERS)}, not {self.optimizer!r}")
        if not self.learning_rate > 0:
            raise ParameterError("learning_rate", f"must be positive, not {self.learning_rate:g}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ParameterError("lr_schedule", f"must be one of {', '.join(LR_SCHEDULES)}, not {self.lr_schedule!r}")
        if not 0 <= self.lr_end_factor <= 1:
            raise ParameterError("lr_end_factor", f"must be in [0, 1], not {self.lr_end_factor:g}")
        if not isinstance(self.heteroscedastic, bool):
            raise ParameterError("heteroscedastic", f"must be True or False, not {self.heteroscedastic!r}")
        if self.loss not in LOSSES:
            raise ParameterError("loss", f"must be one of {', '.join(LOSSES)}, not {self.loss!r}")
        wanted = "gaussian_nll" if self.heteroscedastic else "mse"
        if self.loss != wanted:
            why = "a heteroscedastic model" if self.heteroscedastic else "a model without a variance output"
            raise ParameterError("loss", f"must be {wanted!r} for {why}, not {self.loss!r}")
        if self.direction not in DIRECTIONS:
            raise ParameterError("direction", f"must be one of {', '.join(DIRECTIONS)}, not {self.direction!r}")
        if self.augment_reverse > 0 and self.direction != "magnitude":
            # A B-scan looks the same driven backwards: reversed windows with negated targets
            # would teach a signed model to shrink every prediction towards zero.
            raise ParameterError(
                "augment_reverse",
                'needs direction = "magnitude": a signed target cannot be read from a reversed window',
            )
        if self.filters is not None and not isinstance(self.filters, str):
            raise ParameterError("filters", f"must be a filter chain's name or None, not {self.filters!r}")

    def to_dict(self) -> dict[str, Any]:
        """Every field by name, plain values (what ``from_dict`` reads back)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls: type[C], values: Mapping[str, Any]) -> C:
        """The config ``to_dict`` (or a TOML/JSON table of the same keys) describes; unknown keys
        and values of the wrong type are refused (``ConfigError`` naming the key), missing keys
        take the defaults, impossible values are refused as ``ConfigError`` too."""
        name = cls.NAME
        if not isinstance(values, Mapping):
            raise ConfigError(f"{name} config must be a table of names and values, not {values!r}")
        kinds = field_kinds(cls)
        unknown = sorted(str(k) for k in set(values) - set(kinds))
        if unknown:
            raise ConfigError(f"unknown {name} config keys {', '.join(unknown)}; known: {', '.join(sorted(kinds))}")
        for key, value in values.items():
            kind, optional = kinds[key]
            if value is None and optional:
                continue
            ok, like = _CHECKS[kind](value), _LIKE[kind]
            if optional:
                like += " or null"
            if not ok:
                raise ConfigError(f"{name} config key {key} must be {like}, not {value!r}")
        try:
            return cls(**values)
        except ParameterError as exc:
            raise ConfigError(f"{name} config: {exc}") from None


def field_kinds(cls: type) -> dict[str, tuple[type, bool]]:
    """Each field's kind (bool, int, float or str; a ``Literal`` of strings is str) and whether
    it may be None, from the annotations."""
    hints = typing.get_type_hints(cls)
    kinds = {}
    for f in fields(cls):
        hint = hints[f.name]
        args = typing.get_args(hint)
        optional = type(None) in args
        if typing.get_origin(hint) is Literal:
            kind: type = str
        else:
            kinds_of = [a for a in args if a is not type(None)] or [hint]
            kind = float if float in kinds_of else kinds_of[0]
        if kind not in _CHECKS:
            raise TypeError(f"{cls.__name__}.{f.name}: a config field must be bool, int, float or str, not {hint}")
        kinds[f.name] = (kind, optional)
    return kinds


def _whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


_CHECKS: dict[type, Callable[[Any], bool]] = {
    bool: lambda v: isinstance(v, bool),
    int: _whole,
    float: is_number,
    str: lambda v: isinstance(v, str),
}
_LIKE = {bool: "true or false", int: "a whole number", float: "a number", str: "a string"}
