"""The sweep machinery: many runs of (case, system, size) cells, spread over
worker processes, saved cell by cell so that a killed sweep resumes.

A *cell* is every run of one (case, system, size). Run ``r`` of a cell draws
its seed from ``SeedSequence([seed, case, system code, size, r])``, so its
result does not depend on which worker ran it, in what order, or whether the
sweep was interrupted. Each finished cell is written atomically to
``DIR/cells/``; a cell whose file exists is not run again (a damaged one is
an error, :meth:`SweepStore.load`).
"""

from __future__ import annotations

import concurrent.futures
import ctypes
import hashlib
import itertools
import json
import multiprocessing
import os
import re
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np
from sim.jit import cache_is_cold, compiling
from tqdm import tqdm

from icarl import NUMERICS
from icarl.config import MAX_STEPS, Config, validate
from icarl.errors import USERS_ERRNOS, MachineError, UserError
from icarl.fast import run_fast_many
from icarl.interrupts import STOPS, ctrl_c_deferred
from icarl.io import (atomic_path, is_count, locked_output_dir, read_json_object, read_npz,
                      remove_stale_temporaries, write_json)
from icarl.learner import SYSTEM_CODES
from icarl.metrics import ULTIMATE_WINDOW
from icarl.robot import Outcome
from icarl.run import setup

RUNS_PER_JOB = 50
"""Runs handed to a worker at a time, which it runs in lockstep
(``icarl.fast.run_fast_many``): enough to keep its lanes busy until the
last runs drain them, few enough to balance two cores (two jobs a cell of
100 runs)."""
JOBS_AHEAD = 4
"""Jobs per worker submitted to the pool ahead of their results."""
MAX_RUNS = 100_000
"""The most runs of a cell (the jobs of a sweep are made up front)."""
MAX_TRIALS = 1_000_000
"""The most trials of a run."""
MAX_CELL = 100_000_000
"""The most runs x trials of a cell, whose table is held in memory (3 bytes
a trial: 300 MB)."""


def check_cell_size(runs_flag: str, runs: int, trials: int) -> None:
    """A :class:`UserError` naming the flag when a cell of ``runs`` runs of
    ``trials`` trials is past :data:`MAX_RUNS`, :data:`MAX_TRIALS` or
    :data:`MAX_CELL` (a mistyped number would fill the memory)."""
    if runs > MAX_RUNS:
        raise UserError(f"{runs_flag} must be at most {MAX_RUNS:,}, got {runs}")
    if trials > MAX_TRIALS:
        raise UserError(f"--trials must be at most {MAX_TRIALS:,}, got {trials}")
    if runs * trials > MAX_CELL:
        raise UserError(f"{runs_flag} x --trials must be at most {MAX_CELL:,} (a cell's results are held in "
                        f"memory), got {runs} x {trials}")


WORKERS_PER_CPU = 8
"""``--workers`` may be at most this many per CPU of the machine: each is a
process of its own (a hundred megabytes), and a mistyped 1000 would fork a
thousand."""


def check_workers(workers: int) -> None:
    """A :class:`UserError` for a ``--workers`` below 1 or past
    :data:`WORKERS_PER_CPU` per CPU."""
    if workers < 1:
        raise UserError(f"--workers must be at least 1, got {workers}")
    cpus = default_workers()
    if workers > WORKERS_PER_CPU * cpus:
        raise UserError(f"--workers must be at most {WORKERS_PER_CPU * cpus} ({WORKERS_PER_CPU} per CPU; this "
                        f"machine has {cpus}), got {workers}")


class WorkerDied(Exception):
    """A worker process of the sweep ended while the sweep ran (killed, or
    out of memory): the jobs it held are lost, so the sweep stops."""


@dataclass(frozen=True)
class Cell:
    case: int
    system: str
    size: int

    @property
    def name(self) -> str:
        return f"case{self.case}-{self.system}-size{self.size:02d}"


@dataclass
class Settings:
    """What makes two sweeps comparable: same trials, runs, seed, configs and
    numerics version (:data:`icarl.NUMERICS`; a sweep.json without one is 1)."""

    runs: int
    trials: int
    seed: int
    configs: dict[str, Config] = field(default_factory=dict)
    numerics: int = NUMERICS

    def cell_key(self, system: str) -> str:
        """What each cell file of ``system`` carries, so that a cell of another
        sweep is refused: a hash of the system's config, the seed and the
        numerics version (a cell's shape holds its runs and trials)."""
        return _short_hash({"config": self.configs[system].to_dict(), "seed": self.seed,
                            "numerics": self.numerics})

    def earlier_cell_key(self, system: str) -> str:
        """What cell files before :meth:`cell_key` carried (``config_hash``):
        a hash of the config alone. Their seed and numerics version are
        those of the ``sweep.json`` beside them, which is checked."""
        return _short_hash(self.configs[system].to_dict())


def _short_hash(data: dict) -> str:
    text = json.dumps(data, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class CellResult:
    """Per-run, per-trial results of one cell."""

    cell: Cell
    successes: np.ndarray  # (runs, trials) uint8, 1 = success
    lengths: np.ndarray  # (runs, trials) int16, steps

    def ultimate_success_rates(self) -> np.ndarray:
        """Per run: the success rate over its last 50 trials."""
        return self.successes[:, -ULTIMATE_WINDOW:].mean(axis=1)


def run_seed(seed: int, cell: Cell, run: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, cell.case, SYSTEM_CODES[cell.system], cell.size, run])


def run_many(cell: Cell, config: Config, trials: int, seed: int, runs: range) -> tuple[np.ndarray, np.ndarray]:
    """Runs of a cell on the compiled fast path, in lockstep: (successes,
    lengths), shape (runs, trials). Each run's are those it has alone."""
    made = [setup(cell.system, cell.size, cell.case, config, run_seed(seed, cell, run)) for run in runs]
    task = made[0][0]
    initials = np.stack([task.sample_initials(initial_rng, trials) for _, _, initial_rng in made])
    outcomes, lengths = run_fast_many([learner for _, learner, _ in made], task, initials, config.kinematic)
    return (outcomes == Outcome.SUCCESS).astype(np.uint8), lengths.astype(np.int16)


def run_one(cell: Cell, config: Config, trials: int, seed: int, run: int) -> tuple[np.ndarray, np.ndarray]:
    """One run on the compiled fast path: (successes, lengths) per trial."""
    successes, lengths = run_many(cell, config, trials, seed, range(run, run + 1))
    return successes[0], lengths[0]


def _job(args: tuple) -> tuple[Cell, int, np.ndarray, np.ndarray]:
    cell, config, trials, seed, first, count = args
    successes, lengths = run_many(cell, config, trials, seed, range(first, first + count))
    return cell, first, successes, lengths


def warm_up(say: bool = False) -> None:
    """Compile (or load from the cache) every kernel before workers fork, so
    no worker pays for compilation; with ``say``, a line says so when the
    cache is cold (seconds, before the progress bar appears)."""
    if say and cache_is_cold():
        print("icarl: compiling the kernels (the first run only; they are cached)", file=sys.stderr, flush=True)
    with compiling():
        for system in SYSTEM_CODES:
            for cell in (Cell(1, system, 2),):
                run_one(cell, Config.defaults(system), 1, 0, 0)


def run_cells(
    cells: list[Cell],
    settings: Settings,
    workers: int,
    on_cell: Callable[[CellResult], None],
    progress: bool = True,
    desc: str = "sweep",
) -> None:
    """Run every run of ``cells``; call ``on_cell`` as each cell completes."""
    if not cells:
        return
    warm_up(say=progress)
    jobs = [
        (cell, settings.configs[cell.system], settings.trials, settings.seed, first,
         min(RUNS_PER_JOB, settings.runs - first))
        for cell in cells
        for first in range(0, settings.runs, RUNS_PER_JOB)
    ]
    pending = {cell: {} for cell in cells}
    with _pool(min(workers, len(jobs))) as pool, tqdm(total=len(cells) * settings.runs, unit="run", desc=desc,
                                      disable=not progress, dynamic_ncols=True, mininterval=0.5) as bar:
        for cell, first, successes, lengths in pool(jobs):
            pending[cell][first] = (successes, lengths)
            bar.update(successes.shape[0])
            if sum(s.shape[0] for s, _ in pending[cell].values()) == settings.runs:
                chunks = pending.pop(cell)
                ordered = [chunks[k] for k in sorted(chunks)]
                with ctrl_c_deferred():  # a cell done is saved whole, not lost to a Ctrl-C in its write
                    on_cell(CellResult(cell, np.concatenate([s for s, _ in ordered]),
                                       np.concatenate([l for _, l in ordered])))


_BLOCKED = {signal.SIGINT, *STOPS}
"""Blocked while a worker is forked, until its initializer has set what they do."""


_PR_SET_PDEATHSIG = 1
"""Linux's prctl option: a signal for this process when its parent dies."""


def _start_worker(sweep_pid: int) -> None:
    """In a worker: Ctrl-C reaches the whole process group, and the sweep
    stops its workers itself, so a worker's own traceback would be noise.
    SIGTERM and SIGHUP end it at once, as by default: the pool's terminate
    sends SIGTERM, and the handlers forked from the sweep's process would
    have the worker raise ``KeyboardInterrupt`` instead, with a traceback.
    A worker dies with the sweep: killed (SIGKILL, the out-of-memory
    killer), the sweep stops no one, and its workers would wait for jobs
    for ever, holding the lock on its directory that a resume needs."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for number in STOPS:
        signal.signal(number, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != sweep_pid:  # it died before the prctl took hold
        os._exit(1)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _BLOCKED)  # blocked while it was forked


class _pool:
    """Jobs over a fork pool of worker processes, results as they come
    (``concurrent.futures``), or in-process for one worker. A worker that
    dies (killed, out of memory) breaks the pool: :class:`WorkerDied`. On
    leaving early (Ctrl-C, a dead worker, an error) the jobs not started
    are cancelled and the workers stopped, not waited for."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.executor: concurrent.futures.ProcessPoolExecutor | None = None
        self.worker_pids: set[int] = set()

    def __enter__(self) -> Callable[[list], Iterator]:
        if self.workers <= 1:
            return lambda jobs: map(_job, jobs)
        # The workers fork at the first job submitted (all of them, with the
        # fork context): here, before the caller's progress bar starts a
        # thread of its own. A worker starts with the signal mask of the
        # thread that forked it: with SIGINT, SIGTERM and SIGHUP blocked
        # here, none can take one before its initializer has set what they
        # do. (This process still can: another of its threads takes the
        # signal, or it waits for the unblock.)
        before = {p.pid for p in multiprocessing.active_children()}
        signal.pthread_sigmask(signal.SIG_BLOCK, _BLOCKED)
        try:
            self.executor = concurrent.futures.ProcessPoolExecutor(
                self.workers, mp_context=multiprocessing.get_context("fork"), initializer=_start_worker,
                initargs=(os.getpid(),))
            self.executor.submit(int)
        finally:
            self.worker_pids = {p.pid for p in multiprocessing.active_children()} - before
            try:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, _BLOCKED)
            except BaseException:  # a Ctrl-C that came meanwhile: __exit__ will not run, so stop the pool here
                self.__exit__(KeyboardInterrupt)
                raise
        return self._unordered

    def _unordered(self, jobs: list) -> Iterator:
        """The results of ``jobs`` as they come, with at most
        :data:`JOBS_AHEAD` per worker submitted and not yet taken: a future
        held for each job of a sweep of many runs took a gigabyte."""
        todo = iter(jobs)
        pending = {self.executor.submit(_job, job) for job in itertools.islice(todo, JOBS_AHEAD * self.workers)}
        while pending:
            done, pending = concurrent.futures.wait(pending, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in done:
                try:
                    result = future.result()
                except concurrent.futures.process.BrokenProcessPool:
                    raise WorkerDied() from None
                job = next(todo, None)
                if job is not None:
                    pending.add(self.executor.submit(_job, job))
                yield result

    def __exit__(self, *exc: object) -> None:
        if self.executor is None:
            return
        if exc[0] is None:
            self.executor.shutdown(wait=True)
            return
        # A second stop is held back to the end: one between the cancelling
        # and the terminating left a worker at its job, for the exit to wait on.
        with ctrl_c_deferred():
            for process in multiprocessing.active_children():
                if process.pid in self.worker_pids:
                    process.terminate()  # a job under way could run for minutes
            # The pool's thread joined here, not at the interpreter's exit:
            # there CPython 3.11 could wake it through the pipe it was closing,
            # with "Exception ignored ... Bad file descriptor" after the last line.
            self.executor.shutdown(wait=True, cancel_futures=True)


# -- storage ----------------------------------------------------------------


class SweepStore:
    """A sweep directory: ``sweep.json`` (the settings) and ``cells/*.npz``."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.cells_dir = self.root / "cells"

    def check(self, settings: Settings) -> Settings:
        """Refuse to mix sweeps: the directory must hold no sweep, or one with
        the same settings. Returns them merged with the configs of other
        systems it holds. A ``sweep.json`` with no cell file beside it (a
        first attempt stopped, or refused, before any cell was saved) holds
        nothing to protect: it is replaced."""
        stored = self.load_settings()
        if stored is None or not any(self.cells_dir.glob("*.npz")):
            return settings
        if stored.numerics != settings.numerics:
            raise UserError(f"{self.root} holds a sweep made by numerics version {stored.numerics}, not "
                            f"{settings.numerics} (the results of this version differ): use another --out "
                            "rather than mix sweeps")
        for name in ("runs", "trials", "seed"):
            if getattr(stored, name) != getattr(settings, name):
                raise UserError(
                    f"{self.root} holds a sweep with {name}={getattr(stored, name)}, not "
                    f"{getattr(settings, name)}: use another --out rather than mix sweeps")
        for system, config in settings.configs.items():
            if system in stored.configs and stored.configs[system] != config:
                raise UserError(f"{self.root} holds a sweep with a different {system} config: "
                                "use another --out rather than mix sweeps")
        return Settings(settings.runs, settings.trials, settings.seed, {**stored.configs, **settings.configs})

    def prepare(self, settings: Settings) -> None:
        """Create the directory and write ``sweep.json`` with ``settings``:
        what :meth:`check` returned."""
        try:
            self.cells_dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            if err.errno not in USERS_ERRNOS:  # a full disk: the machine's failure, not the input's
                raise
            raise UserError(f"cannot write to output directory {self.root}: {err.strerror or err}") from None
        write_json(self.root / "sweep.json", {
            "numerics": settings.numerics, "runs": settings.runs, "trials": settings.trials, "seed": settings.seed,
            "configs": {s: c.to_dict() for s, c in sorted(settings.configs.items())},
        })

    def load_settings(self) -> Settings | None:
        path = self.root / "sweep.json"
        if not path.exists():
            return None
        try:
            data = read_json_object(path)
            numbers = {name: _whole_number(data, name) for name in ("runs", "trials", "seed")}
            numerics = _whole_number({"numerics": 1, **data}, "numerics")
            configs = data["configs"]
            if not isinstance(configs, dict):
                raise ValueError(f"configs must be an object of system: config, got {type(configs).__name__}")
            for system, config in configs.items():
                if system not in SYSTEM_CODES:
                    raise ValueError(f"configs names an unknown system {system!r}")
                if not isinstance(config, dict):
                    raise ValueError(f"configs.{system} must be an object, got {type(config).__name__}")
            loaded = {s: Config.from_dict(c) for s, c in configs.items()}
            for config in loaded.values():
                validate(config)  # a value out of its range is a damaged file, not another sweep
            return Settings(numbers["runs"], numbers["trials"], numbers["seed"], loaded, numerics)
        except KeyError as err:
            raise UserError(f"{path} is not a sweep description: it has no {err}") from None
        except (OSError, ValueError) as err:  # json's and Config's errors are ValueErrors
            raise UserError(f"{path} is not a sweep description: {err}") from None

    def path(self, cell: Cell) -> Path:
        return self.cells_dir / f"{cell.name}.npz"

    def remove_stale_temporaries(self) -> None:
        """Remove the temporary files of ``sweep.json`` and of cell files that a
        sweep killed while saving one left; for the holder of the directory's
        lock. (The report's files are not among them: a report may be written
        beside a running sweep.)"""
        remove_stale_temporaries(self.root, lambda name: name == "sweep.json")
        remove_stale_temporaries(self.cells_dir,
                                 lambda name: name.endswith(".npz") and cell_named(name[:-4]) is not None)

    def has(self, cell: Cell) -> bool:
        return self.path(cell).exists()

    def save(self, result: CellResult, settings: Settings) -> None:
        with atomic_path(self.path(result.cell)) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(
                fh, successes=result.successes, lengths=result.lengths,
                cell_key=np.array(settings.cell_key(result.cell.system)), cell=np.array(result.cell.name),
            )

    def load(self, cell: Cell, settings: Settings | None = None) -> CellResult:
        """The saved cell, which must belong to the sweep ``settings``
        describes (default: this directory's ``sweep.json``). A damaged file,
        or one of another sweep (copied in, or left from before a lost
        ``sweep.json``), is a :class:`UserError`, not recomputed: it may be
        the only copy of hours of runs, or a sign of a failing disk, so
        deleting it is the user's call."""
        path = self.path(cell)
        if settings is None:
            settings = self.load_settings()
            if settings is None:
                raise UserError(f"{self.root} has no sweep.json to say which sweep {path} belongs to")
        try:
            arrays = read_npz(path, ("successes", "lengths"), optional=("cell_key", "config_hash", "cell"))
            successes, lengths = arrays["successes"], arrays["lengths"]
            if successes.ndim != 2 or successes.shape != lengths.shape:
                raise ValueError(f"successes {successes.shape} and lengths {lengths.shape} "
                                 "are not one (runs, trials) table")
            if not (np.issubdtype(successes.dtype, np.integer) and ((successes == 0) | (successes == 1)).all()):
                raise ValueError("successes are not all 0 or 1")
            if not (np.issubdtype(lengths.dtype, np.integer) and ((lengths >= 0) & (lengths <= MAX_STEPS)).all()):
                raise ValueError(f"lengths are not all whole numbers of steps in [0, {MAX_STEPS}]")
            if "cell_key" not in arrays and "config_hash" not in arrays:
                raise ValueError("it has no array 'cell_key'")
        except (OSError, ValueError) as err:
            raise UserError(f"corrupt cell file {path} ({err}); delete it and rerun the sweep to recompute "
                            "that cell") from None
        if cell.system not in settings.configs:
            where = self.root / "sweep.json"
            has = f"{where} holds no" if where.exists() else f"{self.root} has no sweep.json, so no"
            raise UserError(f"{has} {cell.system} config to check cell file {path} against: rerun the sweep with "
                            f"{cell.system} among --systems, or delete the cell")
        max_steps = settings.configs[cell.system].task.max_steps
        if lengths.max(initial=0) > max_steps:
            raise UserError(f"corrupt cell file {path} (lengths past the sweep's task.max_steps ({max_steps})); "
                            "delete it and rerun the sweep to recompute that cell")
        if "cell" in arrays and str(arrays["cell"]) != cell.name:  # (files saved before it was kept cannot say)
            raise UserError(f"cell file {path} holds the runs of {arrays['cell']}, not {cell.name} (copied or "
                            "renamed?): delete it and rerun the sweep to recompute that cell")
        other = None
        if successes.shape != (settings.runs, settings.trials):
            other = (f"{successes.shape[0]} runs of {successes.shape[1]} trials, not "
                     f"{settings.runs} of {settings.trials}")
        elif "cell_key" in arrays:
            if str(arrays["cell_key"]) != settings.cell_key(cell.system):
                other = "another config, seed or numerics version"
        elif str(arrays["config_hash"]) != settings.earlier_cell_key(cell.system):  # made by an earlier version
            other = "another config"
        if other is not None:
            raise UserError(f"cell file {path} is of another sweep ({other}): delete it and rerun the sweep "
                            "to recompute that cell, rather than mix sweeps")
        return CellResult(cell, successes, lengths)

    def stored_cells(self) -> list[Cell]:
        """The cells saved here. A file whose name is not exactly a cell's
        name (a copy, a rename) is not part of the sweep and is passed over."""
        cells = [cell_named(path.stem) for path in sorted(self.cells_dir.glob("case*-*-size*.npz"))]
        return [cell for cell in cells if cell is not None]


_CELL_NAME = re.compile(r"case(?P<case>[0-9]+)-(?P<system>[a-z]+)-size(?P<size>[0-9]+)")


def cell_named(name: str) -> Cell | None:
    """The cell whose :attr:`Cell.name` is exactly ``name`` (not case01 or
    size2: another spelling is not that cell's), or ``None``."""
    match = _CELL_NAME.fullmatch(name)
    if match is None or match["system"] not in SYSTEM_CODES:
        return None
    cell = Cell(int(match["case"]), match["system"], int(match["size"]))
    return cell if cell.name == name else None


def _whole_number(data: dict, name: str) -> int:
    """``data[name]``, which must be a JSON whole number >= 0."""
    value = data[name]
    if not is_count(value):
        raise ValueError(f"{name} must be a whole number (0 or more), got {json.dumps(value)}")
    return value


def sweep(
    store: SweepStore,
    cells: Iterable[Cell],
    settings: Settings,
    workers: int,
    progress: bool = True,
    desc: str = "sweep",
) -> list[CellResult]:
    """Run the cells ``store`` lacks, save each as it finishes, and return
    the results of all of ``cells``."""
    cells = list(cells)
    results: dict[Cell, CellResult] = {}

    def on_cell(result: CellResult) -> None:
        store.save(result, settings)
        results[result.cell] = result

    try:
        # Locked before sweep.json is read: a second sweep into the directory
        # would redo every cell, or replace a sweep.json the first one has no
        # cell beside yet. The finished cells are read first, so that a
        # damaged one, or one of another sweep, stops the sweep before any
        # work or a new sweep.json.
        with locked_output_dir(store.root):
            store.remove_stale_temporaries()
            merged = store.check(settings)
            stored = {c: store.load(c, merged) for c in store.stored_cells()}  # every one: the report reads them
            results.update((c, stored[c]) for c in cells if c in stored)
            store.prepare(merged)
            run_cells([c for c in cells if c not in results], settings, workers, on_cell, progress, desc)
    except KeyboardInterrupt:
        # Counted on disk: a stop while the saved cells are read back has none in memory yet.
        raise KeyboardInterrupt(f"{sum(map(store.has, cells))} of {len(cells)} cells saved in {store.root}; "
                                "rerun the same command to resume") from None
    except WorkerDied:
        raise MachineError(f"a worker process died (killed, or out of memory?); {len(results)} of {len(cells)} cells "
                        f"saved in {store.root}; rerun the same command to resume") from None
    return [results[c] for c in cells]


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
