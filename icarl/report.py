"""Tables and figures of a sweep, made from the saved cells alone.

* ``results.csv``: ``case,system,size,runs,trials,ultimate_success_rate,
  ci95_low,ci95_high``; the rate is the mean over runs of each run's success
  rate over its last 50 trials, a fraction in 0..1, and the interval is the
  95% t-interval of that mean over runs, clipped to 0..1 (``nan`` for a
  single run).
* ``results.md``: one table per case like the paper's (sizes as rows,
  systems as columns, percent), case 1 beside the paper's Table 1.
* ``learning_curves_case{N}.png``: success rate per trial averaged over runs,
  smoothed over a trailing window, for sizes 5 and 8, the three systems in
  each panel.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from icarl.config import SYSTEMS
from icarl.errors import UserError
from icarl.io import atomic_path, report_lock
from icarl.metrics import rolling_rate
from icarl.sweep import Cell, CellResult

PAPER_CASE1 = {
    # size: (baseline, direct, indexed), ultimate success rate in percent (spec section 4).
    2: (4.24, 45.40, 2.94),
    3: (0.06, 42.16, 1.90),
    4: (30.58, 80.11, 47.26),
    5: (6.78, 91.12, 77.66),
    6: (66.12, 92.78, 93.00),
    7: (88.60, 94.08, 95.94),
    8: (92.10, 93.92, 95.84),
    9: (91.34, 90.40, 97.24),
    10: (92.82, 86.26, 96.32),
}
CURVE_SIZES = (5, 8)
CURVE_WINDOW = 20
COLORS = {"baseline": "tab:gray", "direct": "tab:orange", "indexed": "tab:blue"}


@dataclass(frozen=True)
class Row:
    case: int
    system: str
    size: int
    runs: int
    trials: int
    ultimate_success_rate: float
    ci95_low: float
    ci95_high: float


def summarize(result: CellResult) -> Row:
    rates = result.ultimate_success_rates()
    n = rates.size
    mean = float(rates.mean())
    c = result.cell
    if n < 2:  # no interval from one run (max and min would turn NaN into 0 and 1)
        return Row(c.case, c.system, c.size, n, result.successes.shape[1], mean, math.nan, math.nan)
    half = float(stats.t.ppf(0.975, n - 1) * rates.std(ddof=1) / math.sqrt(n))
    return Row(c.case, c.system, c.size, n, result.successes.shape[1], mean,
               max(0.0, mean - half), min(1.0, mean + half))


def rows_of(results: list[CellResult]) -> list[Row]:
    rows = [summarize(r) for r in results]
    return sorted(rows, key=lambda r: (r.case, SYSTEMS.index(r.system), r.size))


def gaps(cells: list[Cell]) -> list[Cell]:
    """The cells that a report of ``cells`` lays out but lacks: per case,
    every system and size that case has, less those it has (a cell file
    deleted, or sweeps of other sizes into one directory)."""
    missing = []
    for case in sorted({c.case for c in cells}):
        mine = {(c.system, c.size) for c in cells if c.case == case}
        systems = [s for s in SYSTEMS if any(k[0] == s for k in mine)]
        missing += [Cell(case, s, n) for s in systems for n in sorted({k[1] for k in mine}) if (s, n) not in mine]
    return missing


def gaps_warning(cells: list[Cell], root: Path) -> str | None:
    """A line naming the :func:`gaps` of a report of ``cells`` from the
    sweep directory ``root``, or ``None``."""
    missing = gaps(cells)
    if not missing:
        return None
    names = ", ".join(c.name for c in missing[:4]) + (f" and {len(missing) - 4} more" if len(missing) > 4 else "")
    return (f"the report has no result for {names} ({root / 'cells'} holds no file for "
            f"{'it' if len(missing) == 1 else 'them'}: blank in results.md, absent from results.csv)")


def csv_text(rows: list[Row]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["case", "system", "size", "runs", "trials", "ultimate_success_rate", "ci95_low", "ci95_high"])
    for r in rows:
        writer.writerow([r.case, r.system, r.size, r.runs, r.trials, f"{r.ultimate_success_rate:.6f}",
                         f"{r.ci95_low:.6f}", f"{r.ci95_high:.6f}"])
    return out.getvalue()


def markdown_text(rows: list[Row]) -> str:
    lines = []
    for case in sorted({r.case for r in rows}):
        mine = {(r.system, r.size): r for r in rows if r.case == case}
        systems = [s for s in SYSTEMS if any(k[0] == s for k in mine)]
        sizes = sorted({k[1] for k in mine})
        runs = sorted({r.runs for r in mine.values()})
        trials = sorted({r.trials for r in mine.values()})
        lines.append(f"### Case {case}: ultimate success rate, % "
                     f"({'/'.join(map(str, runs))} runs of {'/'.join(map(str, trials))} trials; ± half the width of the 95% CI, clipped to 0-100%)")
        lines.append("")
        header = ["size"] + systems
        if case == 1:
            header += [f"paper {s}" for s in systems]
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        for size in sizes:
            cells = [str(size)]
            for s in systems:
                r = mine.get((s, size))
                cells.append("" if r is None else _pct(r))
            if case == 1:
                for s in systems:
                    paper = PAPER_CASE1.get(size)
                    cells.append("" if paper is None else f"{paper[SYSTEMS.index(s)]:.2f}")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def _pct(r: Row) -> str:
    rate = 100 * r.ultimate_success_rate
    if math.isnan(r.ci95_low):
        return f"{rate:.2f}"
    half = 100 * (r.ci95_high - r.ci95_low) / 2
    return f"{rate:.2f} ± {half:.1f}"


def learning_curves(path: Path, results: list[CellResult], case: int) -> bool:
    """Write the case's learning-curve figure; False if no size-5/8 cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_key = {(r.cell.system, r.cell.size): r for r in results if r.cell.case == case}
    sizes = [s for s in CURVE_SIZES if any(k[1] == s for k in by_key)]
    if not sizes:
        return False
    fig, axes = plt.subplots(1, len(sizes), figsize=(6 * len(sizes), 4), sharey=True, squeeze=False)
    for ax, size in zip(axes[0], sizes):
        for system in SYSTEMS:
            r = by_key.get((system, size))
            if r is None:
                continue
            curve = rolling_rate(r.successes.mean(axis=0), CURVE_WINDOW)
            label = system if system == "baseline" else f"{system} ICARL"
            ax.plot(np.arange(1, curve.size + 1), curve, label=f"{label} ({r.successes.shape[0]} runs)",
                    color=COLORS[system])
        ax.set_title(f"case {case}, size {size}")
        ax.set_xlabel("trial")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right")
    axes[0][0].set_ylabel(f"success rate (mean over runs,\ntrailing {CURVE_WINDOW}-trial window)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return True


REPORT_FILES = ("results.csv", "results.md", "learning_curves_case1.png", "learning_curves_case2.png")
"""What :func:`write_report` may write into the sweep directory."""


def check_report_paths(out: Path) -> None:
    """Refuse, before a sweep computes anything, a report file name that a
    directory already holds (the report would fail only at the end)."""
    for name in REPORT_FILES:  # (a figure of a case with no size-5/8 cell is not written, but is refused too)
        if (out / name).is_dir():
            raise UserError(f"{out / name} is a directory, where the report writes a file: move it, "
                            "or give another --out")


def write_report(out: Path, results: list[CellResult]) -> list[Path]:
    """Write results.csv, results.md and the figures into ``out``, holding
    its report lock (:func:`icarl.io.report_lock`: a second report there,
    seconds long, is waited for, and a killed one's temporaries removed)."""
    with report_lock(out, REPORT_FILES):
        return _write_report(out, results)


def _write_report(out: Path, results: list[CellResult]) -> list[Path]:
    rows = rows_of(results)
    written = []
    for name, text in (("results.csv", csv_text(rows)), ("results.md", markdown_text(rows))):
        with atomic_path(out / name) as tmp:
            tmp.write_text(text)
        written.append(out / name)
    for case in sorted({r.cell.case for r in results}):
        path = out / f"learning_curves_case{case}.png"
        if learning_curves(path, results, case):
            written.append(path)
    return written
