"""``icarl reproduce``: the paper's sweep (spec section 4), fast and resumable.

Every (case, system, size) cell runs ``--runs`` fresh learners of
``--trials`` trials each on the compiled fast path, spread over ``--workers``
processes. Finished cells are saved atomically under ``DIR/cells/``; rerun
the same command with the same ``--out`` after an interruption and only the
missing cells are computed, with results identical to an uninterrupted sweep.
Then ``DIR`` gets ``results.csv``, ``results.md`` and the learning-curve
figures (``icarl.report``). ``--from DIR`` remakes those from disk alone,
and so takes none of the flags that describe a sweep.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from icarl.config import SYSTEMS, Config
from icarl.errors import UserError
from icarl.io import check_lookup, locked_output_dir, output_dir, path_arg, refuse_others_output
from icarl.run import MAX_SIZE, MIN_SIZE, check_seed
from icarl.sweep import Cell, Settings, SweepStore, check_cell_size, check_workers, default_workers, sweep

SWEEP_FLAGS = ("cases", "systems", "sizes", "runs", "trials", "seed", "workers", "config", "out")
"""The flags that describe a sweep. ``--from`` remakes the report of a sweep
already made, so it refuses them rather than ignore them, but ``--out``,
which says where that report goes."""


@dataclass
class ReproduceArgs:
    cases: list[int] = field(default_factory=lambda: [1, 2])
    systems: list[str] = field(default_factory=lambda: list(SYSTEMS))
    sizes: list[int] = field(default_factory=lambda: list(range(2, 11)))
    runs: int = 100
    trials: int = 500
    seed: int = 0
    workers: int = field(default_factory=default_workers)
    config: Path | None = None
    out: Path = Path("results")
    source: Path | None = None
    progress: bool = True

    def cells(self) -> list[Cell]:
        return [Cell(c, s, n) for c in self.cases for s in self.systems for n in self.sizes]


def parse_sizes(text: str) -> list[int]:
    """``2-10``, ``5,8`` or a mix such as ``2-4,8``."""
    sizes: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part:
                if part.count("-") > 1:  # 2--5: no negative size, so no reversed range to suggest
                    raise ValueError(part)
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo:
                    raise UserError(f"--sizes range {part.strip()} is reversed: write {hi}-{lo}")
                sizes.extend((lo, hi))  # checked before the range is spelled out (2-1000000000)
                if MIN_SIZE <= lo and hi <= MAX_SIZE:
                    sizes.extend(range(lo + 1, hi))
            else:
                sizes.append(int(part))
    except ValueError:
        raise UserError(f"--sizes must look like 2-10 or 5,8, got {text!r}") from None
    bad = [s for s in sizes if not MIN_SIZE <= s <= MAX_SIZE]
    if bad:
        raise UserError(f"--sizes must lie in {MIN_SIZE}..{MAX_SIZE}, got {bad[0]}")
    return sorted(set(sizes))


def parse_systems(text: str) -> list[str]:
    systems = [s.strip() for s in text.split(",") if s.strip()]
    for s in systems:
        if s not in SYSTEMS:
            raise UserError(f"unknown system {s!r}: choose from {', '.join(SYSTEMS)}")
    if not systems:
        raise UserError("--systems is empty")
    return [s for s in SYSTEMS if s in systems]


def parse_cases(text: str) -> list[int]:
    cases = []
    for part in text.split(","):
        if part.strip() not in ("1", "2"):
            raise UserError(f"unknown case {part.strip()!r}: choose 1, 2 or 1,2")
        cases.append(int(part))
    return sorted(set(cases))


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d = ReproduceArgs()
    p = subparsers.add_parser("reproduce", help="run the paper's sweep", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    # The sweep flags have no argparse default (SUPPRESS: absent unless given), so
    # that --from can tell them apart from flags left out; _handle fills in ReproduceArgs'.
    none = argparse.SUPPRESS
    p.add_argument("--cases", default=none, help="cases, e.g. 1 or 1,2 (default 1,2)")
    p.add_argument("--systems", default=none, help="systems, comma-separated (default all three)")
    p.add_argument("--sizes", default=none, help="sizes, e.g. 2-10 or 5,8 (default 2-10)")
    p.add_argument("--runs", type=int, default=none, help=f"runs per cell (default {d.runs})")
    p.add_argument("--trials", type=int, default=none, help=f"trials per run (default {d.trials})")
    p.add_argument("--seed", type=int, default=none, help=f"root seed (default {d.seed})")
    p.add_argument("--workers", type=int, default=none, help=f"worker processes (default: all cores, {d.workers})")
    p.add_argument("--config", type=path_arg, default=none, help="TOML overrides applied to every system's defaults")
    p.add_argument("--out", type=path_arg, default=none, help=f"sweep directory (default {d.out})")
    p.add_argument("--from", dest="source", type=path_arg,
                   help="remake the report from this sweep directory, into it or into --out; run nothing")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.set_defaults(handler=_handle)


def _handle(ns: argparse.Namespace) -> int:
    given = [name for name in SWEEP_FLAGS if hasattr(ns, name)]
    if ns.source is not None:
        refused = [name for name in given if name != "out"]
        if refused:
            raise UserError(f"--from remakes the report of {ns.source} as it is; it takes no "
                            + ", ".join(f"--{name}" for name in refused))
        return report_only(ns.source, getattr(ns, "out", ns.source))
    parsers = {"cases": parse_cases, "systems": parse_systems, "sizes": parse_sizes}
    given_values = {name: parsers.get(name, lambda v: v)(getattr(ns, name)) for name in given}
    reproduce(ReproduceArgs(**given_values, progress=ns.progress))  # the dataclass's defaults for the rest
    return 0


def settings_for(args: ReproduceArgs) -> Settings:
    if args.runs < 1:
        raise UserError(f"--runs must be at least 1, got {args.runs}")
    if args.trials < 1:
        raise UserError(f"--trials must be at least 1, got {args.trials}")
    check_workers(args.workers)
    check_cell_size("--runs", args.runs, args.trials)
    check_seed(args.seed)
    return Settings(args.runs, args.trials, args.seed,
                    {s: Config.load(args.config, s) for s in args.systems})


def reproduce(args: ReproduceArgs) -> list[Path]:
    # scipy.stats: 0.6 s that budget, which imports the parsers, need not pay
    from icarl.report import check_report_paths, write_report

    settings = settings_for(args)
    check_report_paths(check_lookup(args.out))
    refuse_others_output(args.out, "reproduce")
    store = SweepStore(args.out)
    # Counted before the sweep, which computes exactly the cells without a file
    loaded = sum(store.has(c) for c in args.cells())
    started = time.perf_counter()
    results = sweep(store, args.cells(), settings, args.workers, args.progress, desc="reproduce")
    elapsed = time.perf_counter() - started
    # The report covers every cell on disk; those of this sweep are in memory already.
    done = {r.cell: r for r in results}
    try:
        merged = store.load_settings()  # this sweep's and the other systems' the directory holds
        stored = store.stored_cells()
        written = write_report(args.out, [done.get(c) or store.load(c, merged) for c in stored])
    except KeyboardInterrupt:
        raise KeyboardInterrupt(f"{len(results)} of {len(results)} cells saved in {args.out}, the report not "
                                "wholly written; rerun the same command to write it") from None
    others = len(stored) - len(results)  # cells of earlier sweeps into DIR, of other systems or sizes
    covers = f"; the report covers all {len(stored)} cells in {args.out}" if others else ""
    print(f"{cells_done(len(results) - loaded, loaded, args.out)} in {elapsed:.1f} s{covers}; {wrote(written)}")
    warn_gaps(stored, args.out)
    return written


def warn_gaps(cells: list[Cell], root: Path) -> None:
    from icarl.report import gaps_warning

    warning = gaps_warning(cells, root)
    if warning:
        print(f"icarl reproduce: warning: {warning}", file=sys.stderr)


def wrote(written: list[Path]) -> str:
    """``"wrote A, B"``, saying so when there is no learning-curve figure."""
    text = "wrote " + ", ".join(str(p) for p in written)
    if not any(p.name.startswith("learning_curves") for p in written):
        text += " (no learning curves: they plot sizes 5 and 8, which the sweep lacks)"
    return text


def cells_done(computed: int, loaded: int, out: Path) -> str:
    """``"34 cells computed, 20 loaded from DIR,"``: a resumed sweep's time
    is that of the cells it computed, so it says how many were on disk already."""
    done = f"{computed} cell{'' if computed == 1 else 's'} computed"
    return f"{done}, {loaded} loaded from {out}," if loaded else done


def report_only(source: Path, out: Path) -> int:
    """The report of the sweep in ``source``, written into ``out`` (which may
    be ``source``)."""
    from icarl.report import check_report_paths, write_report

    store = SweepStore(source)
    settings = store.load_settings()
    stored = store.stored_cells()
    if settings is None or not stored:
        raise UserError(f"{source} holds no sweep (no sweep.json or no cells)")
    results = [store.load(c, settings) for c in stored]
    refuse_others_output(check_lookup(out), "reproduce")
    own = Path(out).exists() and os.path.samefile(out, source)
    if not own and (Path(out) / "sweep.json").exists():
        raise UserError(f"{out} holds a sweep of its own (sweep.json), which the report of {source} would not "
                        "describe: give another --out")
    # Into the sweep's own directory, beside a sweep that may be running there;
    # into another, as one more writer of it, locked. (Either way a folder that
    # cannot be written is named before any figure is drawn.)
    with contextlib.nullcontext(output_dir(out)) if own else locked_output_dir(out) as out:
        check_report_paths(out)
        print(wrote(write_report(out, results)))
    warn_gaps(stored, source)
    return 0
