"""The paper's displacement table, for any set of rows: window predictions in, tables and plots out.

``displacement_table(rows, files)`` scores each row (a method: the wheel encoders, calibrated
wheels, Wick.*, GPRFormer, the oracle, a user's model) on each test sequence, as the paper's
Table II does: one column per test sequence (named with its site), one row per method, the
RMSE of the cumulative displacement in millimetres; then the sequences pooled per site and
over the whole test split (``metrics.aggregate``), and the per-step RMSE as a second table;
then, per sequence, where each row's distance ends (its drift, a bias of scale). The
reference is each file's ``aligned/displacement``, read through ``h5.open_sequence``.

The result, a ``DisplacementTable``, writes ``displacement.md`` (our tables, the calibration of
rows that predict a variance, and the paper's published figures beside, clearly apart),
``displacement.csv`` (one line per figure) and the plots of ``plots`` (the paper's qualitative
figures). Nothing here imports torch: rows come as ``WindowPredictions`` (from a model, or read
back from predictions files with ``load_rows``), sequences as file paths.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..atomic import write_text
from ..catalogue import Catalogue
from ..errors import DataError, OutputError, ParameterError
from ..h5 import SequenceFile, open_sequence
from ..metrics import (
    AggregateResult,
    CalibrationResult,
    DisplacementMetric,
    DisplacementResult,
    aggregate,
    calibration,
    window_truth,
)
from .predictions import WindowPredictions, read_predictions

if TYPE_CHECKING:
    from .plots import DisplacementCurves

WHEELS = "Wheel encoders"
CALIBRATED = "Calibrated wheels"
WICK = "Wick.*"
GPRFORMER = "GPRFormer"
ORACLE = "Oracle (floor)"
"""The usual row names. The oracle (the true window displacements through the overlap-add) is
the metric's floor, not a method: it is never marked best."""
ALL = "all test"
"""The column of every test sequence pooled."""
TABLES = {"cumulative": "Cumulative displacement RMSE (mm)", "step": "Per-step displacement RMSE (mm)"}
DRIFT = "Drift: the distance's error at the end (% of the distance driven)"


@dataclass(frozen=True)
class PublishedTable:
    """One dataset's half of the paper's Table II: cumulative displacement RMSE (mm), real data."""

    dataset: str
    columns: tuple[str, ...]
    """The paper's column names."""
    sequences: tuple[str, ...]
    """The same sequences as this toolkit's manifests name them."""
    rows: tuple[tuple[str, tuple[float | None, ...]], ...]
    """(the paper's method name, one figure per column; None where the paper prints -)."""


PUBLISHED: tuple[PublishedTable, ...] = (
    PublishedTable(
        "MarsLGPR",
        ("12-17-01-44", "15-14-58-25", "15-15-42-09", "15-15-55-14"),
        ("01-12-17-01-44", "01-15-14-58-25", "01-15-15-42-09", "01-15-15-55-14"),
        (
            ("Wheel Encoder", (20.65, 27.42, 29.89, 29.62)),
            ("Wick.*", (None, 23.56, 22.46, 19.37)),
            ("GPRFormer (Ours)", (15.59, 13.32, 16.92, 17.58)),
        ),
    ),
    PublishedTable(
        "CMU-GPR",
        ("Seq 1", "Seq 3", "Seq 7", "Seq 9"),
        ("A.1", "A.3", "A.7", "A.9"),
        (
            ("Wheel Encoder", (9.72, 4.12, 4.20, 3.55)),
            ("Wick.*", (22.02, 18.32, 14.54, 14.09)),
            ("GPRFormer (Ours)", (8.62, 7.64, 6.51, 5.98)),
        ),
    ),
)
"""The paper's Table II as printed (its ``table:rmse-comp``)."""


@dataclass(frozen=True, eq=False)
class ScoredSequence:
    """A test sequence as the table needs it: its reference steps and times, from its file."""

    name: str
    site: str | None
    path: Path
    reference: np.ndarray
    """``aligned/displacement`` (m, NaN where masked and at step 0)."""
    time: np.ndarray
    """``gpr/stamps`` less the first (s): when each trace, and the step ending there, was."""

    @property
    def label(self) -> str:
        """The column's name: ``01-10-10-34-04 (sand)``, or the name alone without a site."""
        return f"{self.name} ({self.site})" if self.site else self.name


@dataclass(frozen=True)
class Column:
    """One column of the table: a sequence, a site's sequences pooled, or all of them."""

    label: str
    kind: str
    """``sequence``, ``site`` or ``all``."""
    sequences: tuple[str, ...]
    site: str | None = None


@dataclass(frozen=True)
class Cell:
    """One figure of the table; ``rmse_mm`` NaN where the row has nothing to score there."""

    rmse_mm: float
    steps: int
    complete: bool
    """Whether the row scored every sequence of the column (a pooled figure over fewer is marked)."""


@dataclass(frozen=True, eq=False)
class DisplacementTable:
    """Every row scored on every test sequence; ``to_markdown``, ``to_csv``, ``write``."""

    sequences: tuple[ScoredSequence, ...]
    methods: tuple[str, ...]
    results: Mapping[str, Mapping[str, DisplacementResult]]
    """Per method, per sequence it has predictions for: the metric's result."""
    calibration: Mapping[str, CalibrationResult]
    """Per method whose predictions carry variances: their calibration over all its test windows."""

    @property
    def columns(self) -> list[Column]:
        """Each sequence, then each site pooled (when there are several sites), then all."""
        columns = [Column(s.label, "sequence", (s.name,), s.site) for s in self.sequences]
        sites: dict[str, list[str]] = {}
        for s in self.sequences:
            if s.site:
                sites.setdefault(s.site, []).append(s.name)
        if len(sites) > 1:
            columns += [Column(site, "site", tuple(names), site) for site, names in sites.items()]
        columns.append(Column(ALL, "all", tuple(s.name for s in self.sequences)))
        return columns

    def cell(self, method: str, column: Column, table: str = "cumulative") -> Cell:
        """The figure of ``method`` in ``column``: ``table`` is ``cumulative`` or ``step``."""
        if table not in TABLES:
            raise ParameterError("table", f"must be one of {', '.join(TABLES)}, not {table!r}")
        if method not in self.results:
            raise ParameterError("method", f"{method!r} is not a row of the table ({', '.join(self.methods)})")
        scored = [self.results[method][n] for n in column.sequences if n in self.results[method]]
        scored = [r for r in scored if r.count]
        complete = len(scored) == len(column.sequences)
        if not scored:
            return Cell(math.nan, 0, False)
        if column.kind == "sequence":
            only = scored[0]
            return Cell(only.cumulative_rmse_mm if table == "cumulative" else only.step_rmse_mm, only.count, True)
        pooled: AggregateResult = aggregate(scored)["all"]
        value = pooled.cumulative_rmse_mm if table == "cumulative" else pooled.step_rmse_mm
        return Cell(value, pooled.count, complete)

    def best(self, column: Column, table: str = "cumulative") -> float:
        """The lowest figure of the methods in ``column`` that scored all its sequences (the
        oracle, a floor, left out): what the markdown shows in bold."""
        cells = [self.cell(m, column, table) for m in self.methods if m != ORACLE]
        values = [c.rmse_mm for c in cells if c.complete and math.isfinite(c.rmse_mm)]
        return min(values) if values else math.nan

    def to_markdown(self) -> str:
        """Our two tables, the drift, the calibration (when a row predicts variances), then the
        paper's figures."""
        out = []
        columns = self.columns
        for table, title in TABLES.items():
            out += [f"## {title}", ""]
            out.append("| Method | " + " | ".join(c.label for c in columns) + " |")
            out.append("|---|" + "---:|" * len(columns))
            marked = False
            for method in self.methods:
                cells = []
                for column in columns:
                    cell = self.cell(method, column, table)
                    text = _mm(cell.rmse_mm)
                    if method != ORACLE and cell.complete and cell.rmse_mm == self.best(column, table):
                        text = f"**{text}**"
                    if math.isfinite(cell.rmse_mm) and not cell.complete:
                        text += " †"
                        marked = True
                    cells.append(text)
                out.append(f"| {method} | " + " | ".join(cells) + " |")
            out.append("")
            notes = [
                "Bold: the best of the methods that scored every sequence of the column "
                "(the oracle is the metric's floor, not a method). -: nothing scored there."
            ]
            if marked:
                notes.append("†: pooled over only the column's sequences that the row has predictions for.")
            out += [" ".join(notes), ""]
        out += self._drift_markdown()
        if self.calibration:
            out += _calibration_markdown(self.calibration)
        out += published_markdown()
        return "\n".join(out).rstrip() + "\n"

    def drift(self, method: str, sequence: str) -> float:
        """Where ``method``'s cumulative displacement ends on ``sequence``, as a share of the
        distance driven (``DisplacementResult.drift``); NaN where the row has no predictions there."""
        if method not in self.results:
            raise ParameterError("method", f"{method!r} is not a row of the table ({', '.join(self.methods)})")
        if sequence not in {s.name for s in self.sequences}:
            raise ParameterError("sequence", f"{sequence!r} is not a test sequence of the table")
        result = self.results[method].get(sequence)
        return result.drift if result is not None else math.nan

    def _drift_markdown(self) -> list[str]:
        out = [f"## {DRIFT}", ""]
        out.append("| Method | " + " | ".join(s.label for s in self.sequences) + " |")
        out.append("|---|" + "---:|" * len(self.sequences))
        least: dict[str, float] = {}
        for s in self.sequences:
            drifts = [abs(self.drift(m, s.name)) for m in self.methods if m != ORACLE]
            least[s.name] = min((d for d in drifts if math.isfinite(d)), default=math.nan)
        for method in self.methods:
            cells = []
            for s in self.sequences:
                value = self.drift(method, s.name)
                text = _percent(value)
                if method != ORACLE and abs(value) == least[s.name]:
                    text = f"**{text}**"
                cells.append(text)
            out.append(f"| {method} | " + " | ".join(cells) + " |")
        out += [
            "",
            "How far each row's cumulative displacement ends from the reference's, as a share of the "
            "distance driven (+: ahead of it, so too long when driving forwards). A bias of scale shows "
            "here; the cumulative RMSE adds it up over the sequence. Bold: the least in size (the oracle "
            "is the metric's floor, not a method). -: nothing scored there.",
            "",
        ]
        return out

    def records(self) -> list[dict[str, object]]:
        """One dict per figure, ours then the paper's: what ``to_csv`` writes."""
        lines: list[dict[str, object]] = []
        for table in TABLES:
            for method in self.methods:
                for column in self.columns:
                    cell = self.cell(method, column, table)
                    lines.append(
                        {
                            "source": "ours",
                            "table": table,
                            "method": method,
                            "column": column.label,
                            "kind": column.kind,
                            "site": column.site or "",
                            "sequences": ";".join(column.sequences),
                            "steps": cell.steps,
                            "rmse_mm": cell.rmse_mm if math.isfinite(cell.rmse_mm) else "",
                            "complete": cell.complete,
                            "drift_percent": _drift_percent(self, table, method, column),
                        }
                    )
        for published in PUBLISHED:
            for method, values in published.rows:
                for label, sequence, value in zip(published.columns, published.sequences, values, strict=True):
                    lines.append(
                        {
                            "source": f"paper ({published.dataset}, real data)",
                            "table": "cumulative",
                            "method": method,
                            "column": label,
                            "kind": "sequence",
                            "site": "",
                            "sequences": sequence,
                            "steps": "",
                            "rmse_mm": "" if value is None else value,
                            "complete": value is not None,
                            "drift_percent": "",
                        }
                    )
        return lines

    def to_csv(self) -> str:
        """Every figure, one line each: ``source`` says ours or the paper's (real data)."""
        buffer = io.StringIO()
        lines = self.records()
        writer = csv.DictWriter(buffer, fieldnames=list(lines[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(lines)
        return buffer.getvalue()

    def calibration_csv(self) -> str:
        """One line per row that predicts variances."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        fields = list(CalibrationResult(0, 0, 0.0, 0.0, 0.0).to_dict())
        writer.writerow(["method", *fields])
        for method, result in self.calibration.items():
            writer.writerow([method, *result.to_dict().values()])
        return buffer.getvalue()

    def write(self, out_dir: str | Path, *, plots: bool = True) -> list[Path]:
        """Write ``displacement.md``, ``displacement.csv`` (and ``calibration.csv`` when a row
        predicts variances) and, with ``plots``, ``displacement.png`` (every sequence, as the
        paper's figure) and ``displacement-<sequence>.png`` each; return the paths written.
        Each file is complete or absent (``OutputError``); without matplotlib, ``plots`` raises
        ``UsageError`` before anything is written."""
        from ..figures import require_matplotlib
        from .plots import plot_displacement

        if plots:
            require_matplotlib()
        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{out}: cannot create the directory ({exc.strerror or exc})") from None
        written = [
            write_text(out / "displacement.md", self.to_markdown()),
            write_text(out / "displacement.csv", self.to_csv()),
        ]
        if self.calibration:
            written.append(write_text(out / "calibration.csv", self.calibration_csv()))
        if plots:
            curves = [self.curves(s.name) for s in self.sequences]
            written.append(plot_displacement(out / "displacement.png", curves))
            for one in curves:
                written.append(plot_displacement(out / f"displacement-{_safe(one.sequence)}.png", [one]))
        return written

    def curves(self, sequence: str) -> DisplacementCurves:
        """What ``plots`` draws of ``sequence``: its reference and each row's per-step estimate."""
        from .plots import DisplacementCurves

        found = [s for s in self.sequences if s.name == sequence]
        if not found:
            raise ParameterError("sequence", f"{sequence!r} is not a test sequence of the table")
        s = found[0]
        rows = {m: self.results[m][s.name] for m in self.methods if s.name in self.results[m]}
        return DisplacementCurves(s.name, s.label, s.time, s.reference, rows)


def records_csv(records: Sequence[Mapping[str, object]]) -> str:
    """CSV text of ``records`` (dicts of one set of keys, the header), one line each."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(records[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(records)
    return buffer.getvalue()


def _drift_percent(table: DisplacementTable, name: str, method: str, column: Column) -> float | str:
    """The CSV's ``drift_percent``: on the cumulative table's lines of one sequence only."""
    if name != "cumulative" or column.kind != "sequence":
        return ""
    value = table.drift(method, column.sequences[0])
    return 100 * value if math.isfinite(value) else ""


def _percent(share: float) -> str:
    if not math.isfinite(share):
        return "-"
    text = f"{100 * share:+.1f}"
    return "0.0" if text in ("+0.0", "-0.0") else text


def _mm(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else "-"


def _safe(name: str) -> str:
    """A sequence name as a file name (CMU-GPR's ``A.1`` stays; a path separator does not)."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _calibration_markdown(results: Mapping[str, CalibrationResult]) -> list[str]:
    from ..metrics import EXPECTED_WITHIN_1, EXPECTED_WITHIN_2

    out = [
        "## Calibration of the predicted variances",
        "",
        "| Method | windows | within 1 σ | within 2 σ | mean z² |",
        "|---|---:|---:|---:|---:|",
        f"| calibrated Gaussian | | {EXPECTED_WITHIN_1:.3f} | {EXPECTED_WITHIN_2:.3f} | 1.00 |",
    ]
    for method, r in results.items():
        out.append(f"| {method} | {r.count} | {r.within_1sigma:.3f} | {r.within_2sigma:.3f} | {r.mean_z2:.2f} |")
    out += [
        "",
        "Share of test windows whose true displacement lies within one and two predicted standard deviations "
        "of the prediction, and the mean squared error over the predicted variance: below the Gaussian's "
        "shares (and z² above 1) the variances are over-confident.",
        "",
    ]
    return out


def published_markdown() -> list[str]:
    """The paper's Table II as markdown lines, under a heading that says what they are."""
    out = [
        "## Published (paper): real data, for reference",
        "",
        "The MarsLGPR paper's own figures (its Table II: cumulative displacement RMSE in mm) on the real "
        "test sequences of CMU-GPR and MarsLGPR. They are not comparable column by column with the tables "
        "above: those score the sequences named in their columns (synthetic ones, unless they are these).",
        "",
    ]
    for published in PUBLISHED:
        out.append(
            f"**{published.dataset}** (paper's columns; as this toolkit names them: {', '.join(published.sequences)})"
        )
        out.append("")
        out.append("| Method | " + " | ".join(published.columns) + " |")
        out.append("|---|" + "---:|" * len(published.columns))
        for method, values in published.rows:
            out.append(f"| {method} | " + " | ".join("-" if v is None else f"{v:.2f}" for v in values) + " |")
        out.append("")
    return out


def file_site(f: SequenceFile) -> str | None:
    """Where a converted sequence was recorded, when a manifest says: the first that lists it with
    a site, among a ``manifest.json`` around its sources (``Catalogue.around`` of its recorded
    ``source_root``) and the shipped manifest of its dataset. None if none does."""
    made = f.provenance
    catalogue = Catalogue.around(Path(made.source_root or "."), made.dataset)
    for manifest in catalogue.manifests:
        for entry in manifest.sequences:
            if entry.name == made.sequence and entry.site:
                return entry.site
    return None


def read_test_sequence(
    path: str | Path, name: str | None = None, site_of: Callable[[str], str | None] | None = None
) -> ScoredSequence:
    """One test sequence's reference from its file; ``site_of`` first, else ``file_site``."""
    path = Path(path)
    with open_sequence(path) as f:
        sequence = f.sequence
        if name is not None and name != sequence:
            raise ParameterError("files", f"give {path} as sequence {sequence!r} (the file's own name), not {name!r}")
        reference = f.read("aligned/displacement").astype(np.float64)
        stamps = f.read("gpr/stamps").astype(np.float64)
        site = site_of(sequence) if site_of is not None else None
        if site is None:
            site = file_site(f)
    time = stamps - stamps[0] if stamps.size else stamps
    return ScoredSequence(sequence, site, path, reference, time)


def displacement_table(
    rows: Mapping[str, Sequence[WindowPredictions]],
    files: Mapping[str, str | Path] | Iterable[str | Path],
    *,
    site_of: Callable[[str], str | None] | Mapping[str, str] | None = None,
) -> DisplacementTable:
    """Score every row on every test sequence.

    ``rows``: per method (its name in the table, in the table's order), its predictions, one
    ``WindowPredictions`` per sequence it has (a sequence it lacks shows ``-``, as the paper's
    Wick.* on 12-17-01-44). ``files``: the test sequences' converted files, ``{sequence: path}``
    or the paths alone (the names read from the files), in column order. ``site_of`` names a
    sequence's site (a mapping or a callable; ``SequenceEntry.site`` of a manifest); without
    it, or where it gives None, the manifests around the file say (``file_site``).
    """
    lookup: Callable[[str], str | None] | None = site_of.get if isinstance(site_of, Mapping) else site_of
    named = list(files.items()) if isinstance(files, Mapping) else [(None, p) for p in files]
    if not named:
        raise ParameterError("files", "name no test sequence: give the converted test files")
    sequences = tuple(read_test_sequence(p, n, lookup) for n, p in named)
    names = [s.name for s in sequences]
    if len(set(names)) != len(names):
        raise ParameterError(
            "files", f"name a sequence twice: {', '.join(sorted({n for n in names if names.count(n) > 1}))}"
        )
    by_name = {s.name: s for s in sequences}
    results: dict[str, dict[str, DisplacementResult]] = {}
    calibrations: dict[str, CalibrationResult] = {}
    for method, predictions in rows.items():
        if not isinstance(method, str) or not method:
            raise ParameterError("rows", f"must be keyed by the method's name, not {method!r}")
        scored: dict[str, DisplacementResult] = {}
        pooled: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for p in predictions:
            if not isinstance(p, WindowPredictions):
                raise ParameterError("rows", f"{method}: must hold WindowPredictions, not {type(p).__name__}")
            if p.sequence not in by_name:
                raise ParameterError(
                    "rows",
                    f"{method}: has predictions for {p.sequence!r}, not a test sequence ({', '.join(names)})",
                )
            if p.sequence in scored:
                raise ParameterError("rows", f"{method}: has two sets of predictions for {p.sequence}")
            reference = by_name[p.sequence].reference
            try:
                scored[p.sequence] = DisplacementMetric(p.span).process(p.sequence, p.starts, p.prediction, reference)
            except ParameterError as exc:
                raise ParameterError("rows", f"{method} on {p.sequence}: {exc}") from None
            if p.variance is not None:
                pooled.append((p.prediction, p.variance, window_truth(p.starts, p.span, reference)))
        results[method] = {n: scored[n] for n in names if n in scored}
        if pooled:
            calibrations[method] = calibration(*(np.concatenate(parts) for parts in zip(*pooled, strict=True)))
    return DisplacementTable(sequences, tuple(rows), results, calibrations)


def load_rows(paths: Iterable[str | Path]) -> dict[str, list[WindowPredictions]]:
    """Predictions files (``write_predictions``) as ``rows``: grouped by the model they record,
    in the order the models first appear; ``DataError`` for two files of one model and sequence."""
    rows: dict[str, list[WindowPredictions]] = {}
    seen: dict[tuple[str, str], Path] = {}
    for path in paths:
        read = read_predictions(path)
        key = (read.model, read.predictions.sequence)
        if key in seen:
            raise DataError(f"{path}: {read.model} on {key[1]} again (also in {seen[key]}); give one file of each")
        seen[key] = Path(path)
        rows.setdefault(read.model, []).append(read.predictions)
    return rows
