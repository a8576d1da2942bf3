"""Pictures of a converted sequence, and of one training window: matplotlib, optional.

``plot_sequence(path)`` draws one figure of five panels from a converted ``.h5`` file:

- the radargram as converted (``gpr/traces``: cleaned and stacked, no B-scan filter) and the
  same traces through a filter chain (the paper's by default), against the distance travelled
  along the track and the sample's two-way time in ns;
- the trajectory: the reference (map frame) against the wheel odometry integrated here and the
  controller's odometry as recorded, both moved onto the reference's pose where they start;
- the speed, and the slip (encoder distance over reference distance over a moving window),
  against time, with the stretches where the reference is masked shaded.

``plot_sample(sample)`` draws one window, the dict a ``SequenceDataset`` item is.

Figures are made on matplotlib's Agg canvas directly (``Figure`` + ``FigureCanvasAgg``, never
``pyplot``): no display is needed and no global backend is changed. matplotlib is imported only
inside the functions; without it they raise ``UsageError`` naming the ``plot`` extra.
docs/plot.md says how each panel is computed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from ..figures import figure as _figure
from ..figures import save_png
from ..h5 import open_sequence
from ..platform import Platform
from ..words import plural
from .filters import FilterChain, Step, resolve_filters
from .tracks import dead_reckon, masked_spans, moving_mean, quaternion_yaw, slip_ratio

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

PANELS = ("radargram", "radargram_filtered", "trajectory", "speed", "slip")
"""The label (``Axes.get_label()``) of each panel of ``plot_sequence``'s figure, in drawing order."""
SAMPLE_PANELS = ("bscan", "displacement")
"""The labels of ``plot_sample``'s two panels."""

MASK_COLOUR = "0.6"
NOTE_STYLE = {"ha": "center", "va": "center", "fontsize": 10, "color": "0.3", "wrap": True}


# ---------------------------------------------------------------------------------------------
# What a file holds


@dataclass
class _Stream:
    stamps: np.ndarray
    arrays: dict[str, np.ndarray]


@dataclass
class _Contents:
    sequence: str
    attrs: dict[str, Any]
    gpr_stamps: np.ndarray
    traces: np.ndarray
    streams: dict[str, _Stream]
    """Present streams by group: ``reference``, ``wheels``, ``odom``, ``imu``, ``aligned``."""
    platform: Platform
    """The platform the file was converted with."""
    sample_interval_ns: float
    """Of its GPR traces."""
    max_reference_gap_s: float
    """The longest reference gap the conversion interpolated across."""


_STREAMS = {
    "reference": ("reference/stamps", ["reference/position"]),
    "wheels": ("wheels/stamps", ["wheels/distance", "wheels/linear_velocity"]),
    "odom": ("odom/stamps", ["odom/position", "odom/yaw", "odom/linear_velocity"]),
    "imu": ("imu/stamps", ["imu/yaw"]),
    "aligned": ("gpr/stamps", ["aligned/valid", "aligned/displacement", "aligned/wheel_distance", "aligned/yaw"]),
}


def _read(path: Path) -> _Contents:
    with open_sequence(path) as f:
        sequence, attrs, made = f.sequence, f.attrs, f.provenance
        platform, interval = f.platform, f.sensor.sample_interval_ns
        gpr_stamps, traces = f.read("gpr/stamps"), f.read("gpr/traces")
        streams = {}
        for group, (stamps, names) in _STREAMS.items():
            # A stream counts when its stamps and every array drawn from it are there and not empty.
            if all(f.has(n) for n in [stamps, *names]) and f.length(stamps) > 0:
                streams[group] = _Stream(f.read(stamps), {n.split("/", 1)[1]: f.read(n) for n in names})
        if "reference" in streams and f.has("reference/orientation"):  # a total station has none
            streams["reference"].arrays["orientation"] = f.read("reference/orientation")
    gap = made.parameters.get("max_reference_gap_s")
    gap = float(gap) if isinstance(gap, int | float) and gap > 0 else 1.0
    return _Contents(str(sequence), attrs, gpr_stamps, traces, streams, platform, interval, gap)


def _along_track(c: _Contents) -> tuple[np.ndarray, str, str | None]:
    """Distance travelled at each GPR trace, the axis label, and a note on where it came from.

    The path length: the sum of the reference's step lengths (``|aligned/displacement|``), with
    the encoders' steps (``aligned/wheel_distance``) where the reference is masked; the encoders
    alone without a reference; the trace number without either.
    """
    n = c.gpr_stamps.size
    aligned = c.streams.get("aligned")
    encoder = None
    if aligned is not None and np.isfinite(aligned.arrays["wheel_distance"]).any():
        encoder = aligned.arrays["wheel_distance"]
    elif "wheels" in c.streams:
        wheels = c.streams["wheels"]
        encoder = np.interp(c.gpr_stamps, wheels.stamps, wheels.arrays["distance"].mean(axis=1))
    encoder_steps = None if encoder is None else np.abs(np.diff(encoder, prepend=encoder[:1]))
    note = None
    if aligned is not None and aligned.arrays["valid"].any():
        steps = np.abs(aligned.arrays["displacement"]).copy()
        steps[0] = 0.0
        gaps = ~np.isfinite(steps)
        if encoder_steps is not None:
            steps[gaps] = encoder_steps[gaps]
            if gaps.any():
                note = "distance from the reference; from the encoders where it is masked"
        steps = np.nan_to_num(steps)
    elif encoder_steps is not None:
        steps = np.nan_to_num(encoder_steps)
        note = "no reference: distance from the wheel encoders"
    else:
        return np.arange(n, dtype=np.float64), "trace number", "no reference and no wheel data: x is the trace number"
    return np.cumsum(steps), "distance along the track (m)", note


def _edges(centres: np.ndarray) -> np.ndarray:
    """Cell edges around non-decreasing centres, halfway between neighbours."""
    if centres.size == 1:
        return np.array([centres[0] - 0.5, centres[0] + 0.5])
    mid = (centres[:-1] + centres[1:]) / 2.0
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def _align(
    t: np.ndarray, xy: np.ndarray, yaw: np.ndarray, reference: tuple[np.ndarray, np.ndarray, np.ndarray] | None
) -> np.ndarray:
    """``xy`` moved rigidly so that its pose at the first instant both cover is the reference's."""
    if reference is None or t.size == 0:
        return xy
    rt, rxy, ryaw = reference
    t0 = max(t[0], rt[0])
    p = np.array([np.interp(t0, t, xy[:, 0]), np.interp(t0, t, xy[:, 1])])
    q = np.array([np.interp(t0, rt, rxy[:, 0]), np.interp(t0, rt, rxy[:, 1])])
    turn = np.interp(t0, rt, ryaw) - np.interp(t0, t, yaw)
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    return (xy - p) @ rotation.T + q


# ---------------------------------------------------------------------------------------------
# Drawing


def _note(ax: Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, **NOTE_STYLE)


def _shade(ax: Axes, spans: list[tuple[float, float]], label: str | None = None) -> None:
    for k, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color=MASK_COLOUR, alpha=0.35, lw=0, zorder=0, label=label if k == 0 else None)


def _radargram(
    fig: Figure,
    ax: Axes,
    x_edges: np.ndarray,
    traces: np.ndarray,
    dt_ns: float,
    cmap: str,
    colour_label: str,
) -> None:
    limit = float(np.nanpercentile(np.abs(traces), 99)) if traces.size else 0.0
    limit = limit if np.isfinite(limit) and limit > 0 else 1.0
    y_edges = (np.arange(traces.shape[1] + 1) - 0.5) * dt_ns
    mesh = ax.pcolormesh(
        x_edges, y_edges, traces.T, cmap=cmap, vmin=-limit, vmax=limit, shading="flat", rasterized=True
    )
    ax.set_ylim(y_edges[-1], y_edges[0])  # time runs down, as in every radargram
    ax.set_xlim(x_edges[0], x_edges[-1])
    ax.set_ylabel("two-way time (ns)")
    fig.colorbar(mesh, ax=ax, label=colour_label, pad=0.01, fraction=0.03)


def _filtered(traces: np.ndarray, chain: FilterChain, window: int | None) -> np.ndarray:
    """The chain over the whole sequence as one window, or over blocks of ``window`` traces."""
    if window is None or window >= len(traces):
        return chain(traces)
    return np.concatenate([chain(traces[i : i + window]) for i in range(0, len(traces), window)])


def plot_sequence(
    path: str | Path,
    out: str | Path | None = None,
    *,
    filters: str | FilterChain | Sequence[Step] | None = "paper",
    filter_window: int | None = None,
    slip_window_s: float = 5.0,
    speed_window_s: float = 2.0,
    min_distance: float = 0.1,
    site: str | None = None,
    cmap: str = "seismic",
    figsize: tuple[float, float] = (13.0, 12.5),
    dpi: float = 100.0,
) -> Figure:
    """One figure of a converted sequence file; with ``out``, also written there as a PNG.

    The panels, labelled (``Axes.get_label()``) as in ``PANELS``:

    - ``radargram``: ``gpr/traces`` as converted (cleaned, stacked; no B-scan filter), one
      column per trace at the distance travelled (see below), rows at ``i * dt`` ns with ``dt``
      the sample interval the file's conversion parameters record (0.1 ns);
    - ``radargram_filtered``: the same traces through ``filters`` (``resolve_filters``; the
      paper's chain by default) applied to the whole sequence as one window, or to consecutive
      blocks of ``filter_window`` traces, as a model sees windows;
    - ``trajectory``: ``reference/position`` (x, y; map frame); the wheel odometry integrated
      here by ``dead_reckon`` from ``wheels/distance`` (mean of the sides) with the heading of
      ``imu/yaw`` (or, without an IMU, the wheels' own ``(d_right - d_left) / W``); and
      ``odom/position`` as the controller dead-reckoned it. Both odometry tracks are moved
      rigidly onto the reference's pose at the first instant both cover;
    - ``speed``: the reference's speed (``|dp| / dt`` between consecutive poses, none across a
      gap of more than the conversion's reference gap), ``wheels/linear_velocity`` and
      ``odom/linear_velocity``, each a moving mean over ``speed_window_s``;
    - ``slip``: ``slip_ratio``: encoder distance over reference distance, over a window of
      ``slip_window_s`` seconds centred on each GPR trace (``aligned/wheel_distance`` against
      the sum of ``aligned/displacement``); NaN where the reference moved less than
      ``min_distance`` metres or the window holds a masked trace.

    The distance axis of the radargrams is the path length: the sum of the reference's step
    lengths, with the encoders' steps where the reference is masked (only the encoders without
    a reference; the trace number without either). Masked traces (``aligned/valid`` false) are
    shaded grey on every panel but the trajectory. A stream the file lacks leaves a note in its
    panel; the figure is drawn with what is there. The colour limits of each radargram are
    symmetric, at the 99th percentile of the absolute amplitude.

    ``site`` names the site in the title when the file does not record one (a ``site`` root
    attribute). Raises ``UsageError`` without matplotlib, ``DataError`` for a file that is not a
    converted sequence, ``OutputError`` if ``out`` cannot be written (then nothing is left there).
    """
    if filter_window is not None and filter_window < 1:
        raise ParameterError("filter_window", f"must be at least 1, not {filter_window}")
    if slip_window_s <= 0:
        raise ParameterError("slip_window_s", f"must be positive, not {slip_window_s}")
    if speed_window_s <= 0:
        raise ParameterError("speed_window_s", f"must be positive, not {speed_window_s}")
    chain = resolve_filters(filters)
    fig = _figure(figsize, dpi)  # before reading: a missing matplotlib is said at once
    c = _read(Path(path))
    dt_ns = c.sample_interval_ns
    max_gap = c.max_reference_gap_s
    t0 = float(c.gpr_stamps[0]) if c.gpr_stamps.size else 0.0
    aligned = c.streams.get("aligned")
    valid = aligned.arrays["valid"] if aligned is not None else np.zeros(c.gpr_stamps.size, bool)

    grid = fig.add_gridspec(4, 2, height_ratios=[1.0, 1.0, 0.8, 0.8], width_ratios=[1.0, 1.35])
    ax_raw = fig.add_subplot(grid[0, :], label="radargram")
    ax_filtered = fig.add_subplot(grid[1, :], sharex=ax_raw, sharey=ax_raw, label="radargram_filtered")
    ax_track = fig.add_subplot(grid[2:, 0], label="trajectory")
    ax_speed = fig.add_subplot(grid[2, 1], label="speed")
    ax_slip = fig.add_subplot(grid[3, 1], sharex=ax_speed, label="slip")

    # Title: sequence, site, dataset and split, start time.
    site = site or c.attrs.get("site")
    head = c.sequence + (f"  ·  site {site}" if site else "")
    facts = [str(c.attrs[k]) for k in ("dataset", "split") if c.attrs.get(k)]
    if c.gpr_stamps.size:
        start = datetime.fromtimestamp(t0, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
        span = float(c.gpr_stamps[-1] - c.gpr_stamps[0])
        masked = f"{int((~valid).sum())} masked" if aligned is not None else "no reference aligned"
        facts.append(f"start {start}, {span:.0f} s, {plural(c.gpr_stamps.size, 'GPR trace')}, {masked}")
    fig.suptitle(head + ("\n" + "  ·  ".join(facts) if facts else ""), fontsize=12)

    # Radargrams.
    if c.traces.shape[0] == 0:
        for ax in (ax_raw, ax_filtered):
            _note(ax, "no GPR traces in this file")
    else:
        x, x_label, x_note = _along_track(c)
        x_edges = _edges(x)
        spans_x = masked_spans(x, valid) if aligned is not None else []
        _radargram(fig, ax_raw, x_edges, c.traces, dt_ns, cmap, "amplitude (mV)")
        ax_raw.set_title(f"{c.sequence}: radargram as converted (gpr/traces: cleaned, stacked, no B-scan filter)")
        if chain.steps:
            names = " → ".join(chain.names())
            whole = "the whole sequence as one window"
            scope = f"blocks of {plural(filter_window, 'trace')}" if filter_window else whole
            colour = "amplitude (mV, after gain)" if "sec_gain" in chain.names() else "amplitude (mV)"
            _radargram(fig, ax_filtered, x_edges, _filtered(c.traces, chain, filter_window), dt_ns, cmap, colour)
            ax_filtered.set_title(f"{c.sequence}: filtered ({names}; over {scope})")
        else:
            _radargram(fig, ax_filtered, x_edges, c.traces, dt_ns, cmap, "amplitude (mV)")
            ax_filtered.set_title(f"{c.sequence}: no filter asked for (filters=None): the traces as converted")
        for ax in (ax_raw, ax_filtered):
            for a, b in spans_x:
                ax.axvspan(a, b, facecolor="none", edgecolor=MASK_COLOUR, hatch="//", lw=0)
        notes = [x_note] if x_note else []
        notes += ["hatched: reference masked"] if spans_x else []
        ax_filtered.set_xlabel("; ".join([x_label, *notes]))
        ax_raw.tick_params(labelbottom=False)
        ax_raw.set_xlabel("")

    # Trajectory.
    ref = c.streams.get("reference")
    reference = None
    if ref is not None:
        reference = (ref.stamps, ref.arrays["position"][:, :2], _reference_yaw(ref, aligned, c.gpr_stamps))
        ax_track.plot(*reference[1].T, color="k", lw=2.0, label="reference (map frame)")
    wheels, imu, odom = c.streams.get("wheels"), c.streams.get("imu"), c.streams.get("odom")
    if wheels is not None:
        distance = wheels.arrays["distance"]
        if imu is not None:
            yaw = np.interp(wheels.stamps, imu.stamps, imu.arrays["yaw"])
            label = "wheels + IMU yaw (integrated)"
        else:
            separation = c.platform.wheel_separation
            yaw = (distance[:, 1] - distance[:, 0]) / separation
            label = "wheels, differential yaw (integrated)"
        xy = _align(wheels.stamps, dead_reckon(distance.mean(axis=1), yaw), yaw, reference)
        ax_track.plot(*xy.T, color="tab:orange", lw=1.5, label=label)
    if odom is not None:
        xy = _align(odom.stamps, odom.arrays["position"][:, :2], odom.arrays["yaw"], reference)
        ax_track.plot(*xy.T, color="tab:blue", lw=1.2, ls="--", label="odometry (odom/position)")
    if ax_track.lines:
        first = ax_track.lines[0].get_xydata()[0]
        ax_track.plot(*first, "o", color="tab:green", ms=7, label="start", zorder=5)
        ax_track.set_aspect("equal", adjustable="datalim")
        ax_track.legend(loc="best", fontsize=8, framealpha=0.85)
        missing = [n for n in ("reference", "wheels", "odom") if n not in c.streams]
        if missing:
            ax_track.text(
                0.02,
                0.02,
                "not in this file: " + ", ".join(missing),
                transform=ax_track.transAxes,
                fontsize=8,
                color="0.3",
            )
        if reference is None:
            ax_track.set_title("trajectory (no reference: odometry in its own frame)")
        else:
            ax_track.set_title("trajectory (odometry moved onto the reference's start)")
    else:
        ax_track.set_title("trajectory")
        _note(ax_track, "no reference, wheel or odometry data in this file")
    ax_track.set_xlabel("x (m)")
    ax_track.set_ylabel("y (m)")
    ax_track.grid(True, alpha=0.3)

    # Speed.
    spans_t = masked_spans(c.gpr_stamps - t0, valid) if aligned is not None else []
    _shade(ax_speed, spans_t, "reference masked")
    if ref is not None and ref.stamps.size > 1:
        dt = np.diff(ref.stamps)
        with np.errstate(invalid="ignore", divide="ignore"):
            speed = np.hypot(*np.diff(ref.arrays["position"][:, :2], axis=0).T) / dt
        speed[(dt <= 0) | (dt > max_gap)] = np.nan
        mid = (ref.stamps[:-1] + ref.stamps[1:]) / 2.0
        ax_speed.plot(mid - t0, moving_mean(mid, speed, speed_window_s), color="k", lw=1.6, label="reference")
    if wheels is not None:
        speed = moving_mean(wheels.stamps, wheels.arrays["linear_velocity"], speed_window_s)
        ax_speed.plot(wheels.stamps - t0, speed, color="tab:orange", lw=1.2, label="wheels")
    if odom is not None:
        speed = moving_mean(odom.stamps, odom.arrays["linear_velocity"], speed_window_s)
        ax_speed.plot(odom.stamps - t0, speed, color="tab:blue", lw=1.0, ls="--", label="odometry")
    if ax_speed.lines:
        top = max((np.nanmax(np.abs(line.get_ydata()), initial=0.0) for line in ax_speed.lines), default=0.0)
        if np.isfinite(top) and top > 0:
            ax_speed.set_ylim(min(0.0, ax_speed.get_ylim()[0]), 1.3 * top)  # room for the legend above the lines
        ax_speed.legend(loc="upper center", fontsize=8, ncols=4, framealpha=0.85)
    else:
        _note(ax_speed, "no reference, wheel or odometry data in this file")
    ax_speed.set_title(f"speed (moving mean over {speed_window_s:g} s)")
    ax_speed.set_ylabel("speed (m/s)")
    ax_speed.grid(True, alpha=0.3)
    ax_speed.tick_params(labelbottom=False)

    # Slip.
    _shade(ax_slip, spans_t)
    ax_slip.set_title(f"slip: encoder distance / reference distance, over {slip_window_s:g} s windows")
    has_encoder = aligned is not None and np.isfinite(aligned.arrays["wheel_distance"]).any()
    if aligned is not None and valid.any() and has_encoder:
        ratio = slip_ratio(
            c.gpr_stamps,
            aligned.arrays["wheel_distance"],
            aligned.arrays["displacement"],
            valid,
            slip_window_s,
            min_distance,
        )
        ax_slip.axhline(1.0, color="0.4", lw=0.8, ls=":", label="no slip")
        ax_slip.plot(c.gpr_stamps - t0, ratio, color="tab:red", lw=1.4, label="encoder / reference")
        finite = ratio[np.isfinite(ratio)]
        if finite.size:
            low, high = np.percentile(finite, [1, 99])
            low, high = min(low, 1.0), max(high, 1.0)
            pad = max(0.05, 0.1 * (high - low))
            ax_slip.set_ylim(low - pad, high + 3 * pad)  # room for the legend above the line
        else:
            _note(ax_slip, f"the reference never moves {min_distance:g} m within {slip_window_s:g} s")
        ax_slip.legend(loc="upper right", fontsize=8, ncols=2, framealpha=0.85)
    else:
        lacking = "reference" if aligned is None or not valid.any() else "wheel data"
        _note(ax_slip, f"no {lacking} in this file: no slip to compute")
    ax_slip.set_ylabel("ratio (m/m)")
    ax_slip.set_xlabel("time since the first GPR trace (s)")
    ax_slip.grid(True, alpha=0.3)
    if c.gpr_stamps.size > 1:
        ax_speed.set_xlim(0.0, float(c.gpr_stamps[-1] - t0))

    if out is not None:
        save_png(fig, out, dpi)
    return fig


def _numpy(value: Any) -> np.ndarray:
    """A tensor (on any device) or array as a numpy array."""
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    return np.asarray(value)


def _reference_yaw(ref: _Stream, aligned: _Stream | None, gpr_stamps: np.ndarray) -> np.ndarray:
    """The reference's yaw: from its orientation, or (positions only) the file's aligned heading."""
    if "orientation" in ref.arrays:
        return quaternion_yaw(ref.arrays["orientation"])
    if aligned is None or not aligned.arrays["valid"].any():
        return np.zeros(ref.stamps.size)
    valid = aligned.arrays["valid"]
    return np.interp(ref.stamps, gpr_stamps[valid], aligned.arrays["yaw"][valid])


def plot_sample(
    sample: Mapping[str, Any],
    out: str | Path | None = None,
    *,
    sample_interval_ns: float | None = None,
    cmap: str = "seismic",
    title: str | None = None,
    figsize: tuple[float, float] = (10.0, 4.5),
    dpi: float = 100.0,
) -> Figure:
    """One window: its B-scan, and the reference's along-track displacement through it.

    ``sample`` is what ``SequenceDataset.__getitem__`` returns (tensors or arrays): ``bscan``
    ``(window, samples)`` is required; ``step_displacement``, ``displacement``,
    ``wheel_displacement``, ``stamps``, ``sequence``, ``index`` and ``valid`` are shown when
    present. Left (label ``bscan``): the traces (columns) against two-way time, colour limits
    symmetric at the largest absolute amplitude. Right (label ``displacement``): the cumulative
    sum of ``step_displacement`` at each trace, and the encoders' ``wheel_displacement`` over the
    window as one point at the last trace. With ``out``, also written there as a PNG.
    """
    if "bscan" not in sample:
        raise ParameterError("sample", "has no 'bscan': give one item of a SequenceDataset")
    bscan = _numpy(sample["bscan"]).astype(np.float64)
    if bscan.ndim != 2:
        raise ParameterError("sample['bscan']", f"must be one window (window, samples), not shape {bscan.shape}")
    fig = _figure(figsize, dpi)
    grid = fig.add_gridspec(1, 2, width_ratios=[1.3, 1.0])
    ax_b = fig.add_subplot(grid[0, 0], label="bscan")
    ax_d = fig.add_subplot(grid[0, 1], label="displacement")
    k = bscan.shape[0]
    limit = float(np.nanmax(np.abs(bscan))) if bscan.size else 0.0
    limit = limit if np.isfinite(limit) and limit > 0 else 1.0
    y_edges = (np.arange(bscan.shape[1] + 1) - 0.5) * (sample_interval_ns or 1.0)
    mesh = ax_b.pcolormesh(np.arange(k + 1) - 0.5, y_edges, bscan.T, cmap=cmap, vmin=-limit, vmax=limit, shading="flat")
    ax_b.set_ylim(y_edges[-1], y_edges[0])
    ax_b.set_xlabel("trace in the window")
    ax_b.set_ylabel("two-way time (ns)" if sample_interval_ns else "sample")
    ax_b.set_title("B-scan (as the model sees it)")
    fig.colorbar(mesh, ax=ax_b, label="amplitude (mV; after the dataset's filters, if any)", pad=0.01, fraction=0.05)

    traces = np.arange(k)
    if "step_displacement" in sample:
        steps = _numpy(sample["step_displacement"]).astype(np.float64)
        ax_d.plot(traces[: steps.size], np.cumsum(steps), "o-", color="k", ms=4, label="reference (cumulative)")
    if "wheel_displacement" in sample:
        wheel = float(_numpy(sample["wheel_displacement"]))
        ax_d.plot([k - 1], [wheel], "s", color="tab:orange", ms=7, label=f"wheels over the window: {wheel:.3f} m")
    if ax_d.lines:
        ax_d.legend(loc="upper left", fontsize=8)
    else:
        _note(ax_d, "no displacement in this sample")
    ax_d.set_xlabel("trace in the window")
    ax_d.set_ylabel("along-track displacement (m)")
    ax_d.set_title("displacement from the first trace")
    ax_d.grid(True, alpha=0.3)

    if title is None:
        parts = [str(sample["sequence"])] if "sequence" in sample else []
        if "index" in sample:
            parts.append(f"window from row {int(_numpy(sample['index']))}")
        if "stamps" in sample:
            stamps = _numpy(sample["stamps"]).astype(np.float64)
            if stamps.size > 1:
                parts.append(f"{stamps[-1] - stamps[0]:.1f} s")
        if "displacement" in sample:
            parts.append(f"displacement {float(_numpy(sample['displacement'])):.3f} m")
        if "valid" in sample and not bool(_numpy(sample["valid"])):
            parts.append("reference masked")
        title = "  ·  ".join(parts) or "one window"
    fig.suptitle(title, fontsize=11)
    if out is not None:
        save_png(fig, out, dpi)
    return fig
