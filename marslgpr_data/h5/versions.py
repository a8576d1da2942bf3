"""Older sequence files in today's terms: the reader reads every version this toolkit wrote.

Users delete their raw bags once converted, so a new format version must never force a
re-conversion. ``current_attrs`` turns the root attributes of an older file into the current
layout (the reader applies it in memory); ``upgrade`` rewrites a file in place with them.

Version 1 (toolkit 0.1.0) recorded the GPR's constants in ``parameters.platform``
(``gpr_samples``, ``gpr_sample_interval_ns``, ``gpr_rate_hz``, ``gpr_stack``,
``gpr_centre_frequency_mhz``), the stack and bound as plain parameters, the wheel joints as
four named Husky wheels, and always held every stream and an oriented reference. Its datasets
are those of version 2 with 200 samples a trace and four joints.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import ConfigError, DataError
from ..topics import parse_topics
from .schema import STREAMS

V1_PLATFORM_GPR = ("gpr_samples", "gpr_sample_interval_ns", "gpr_rate_hz", "gpr_stack", "gpr_centre_frequency_mhz")


def current_attrs(attrs: Mapping[str, Any], version: int, where: str | Path) -> dict[str, Any]:
    """The root attributes of a file of ``version`` as the current version records them."""
    if version != 1:
        return dict(attrs)
    return _from_v1(attrs, where)


def _from_v1(attrs: Mapping[str, Any], where: str | Path) -> dict[str, Any]:
    parameters, topics = attrs.get("parameters"), attrs.get("topics")
    if not isinstance(parameters, dict) or not isinstance(topics, dict):
        return dict(attrs)  # Provenance.from_attrs names what is missing or corrupt
    platform = dict(parameters.get("platform") or {})
    gpr_constants = {k: platform.pop(k) for k in V1_PLATFORM_GPR if k in platform}
    try:
        described = parse_topics({**topics, "format_version": 1}, Path(str(where)), gpr_constants)
    except ConfigError as exc:
        raise DataError(f"{where}: attribute topics is corrupt ({exc}); convert the sequence again") from None
    parameters = {**parameters, "platform": platform}
    # Version 1 recorded the stack and bound used; they override the description only where they differ.
    bound, stack = described.gpr.overriding(parameters.get("gpr_bound_mv"), parameters.get("stack"))
    parameters.update(gpr_bound_mv=bound, stack=stack)
    used = described.gpr.with_overrides(bound, stack)
    return {
        **attrs,
        "format_version": 2,
        "parameters": parameters,
        "topics": described.to_dict(),
        "gpr": {**used.to_dict(), "measured": []},
        "streams": list(STREAMS),  # version 1 always held every stream
        "heading_source": "reference",
    }
