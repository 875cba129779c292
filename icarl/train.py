"""``icarl train``: one run of one learner on one rig.

Trains a fresh learner for ``--trials`` trials through the robot interface,
then writes a run directory:

* ``summary.json``: system, size, case, rig, trials, seed,
  ``ultimate_success_rate`` (over the last 50 completed trials: an aborted
  trial is left out), per-trial outcome and length, the number ``aborted``,
  the full config;
* ``learner.npz``: the final learner state (``icarl.learner.Learner.load``);
* ``learning_curve.png``: rolling success rate and trial lengths.

With ``--record PATH.rrd`` the run is also streamed into a Rerun recording
(``icarl.recording``; open it with ``rerun PATH.rrd``); ``--record-every N``
keeps the world view of every Nth trial only.

``--sweep-run DIR CELL RUN`` trains one run of a sweep of ``icarl
reproduce`` again, with the sweep's settings and that run's seeding (its
summary has ``seed`` null and ``sweep_run``), and says whether it gave the
cell file's successes and trial lengths (exit status 1 if not).

Every file is written atomically, ``summary.json`` last, so a run that is
interrupted never leaves a summary that looks complete.

**Resuming.** While it runs, the run directory holds a checkpoint
(``icarl.checkpoint``: learner, finished trials, generator state), written
every trial on a serial rig and every 50 trials otherwise, and on a lost link
(``icarl.robot.RigDisconnected``) or Ctrl-C. Running the same command again
resumes from it; the outcomes are those of an uninterrupted run. The
checkpoint is removed once ``summary.json`` is written.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import copy
import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from icarl import NUMERICS, __version__, checkpoint
from icarl.checkpoint import IDENTITY_NAMES
from icarl.config import SYSTEMS, Config, config_difference
from icarl.errors import UserError
from icarl.interrupts import ctrl_c_deferred
from icarl.io import (LOCK_NAME, check_lookup, locked_output_dir, path_arg, read_json_object,
                      refuse_others_output, remove_stale_temporaries, write_json)
from icarl.learner import Learner
from icarl.metrics import ULTIMATE_WINDOW, completed_successes, ultimate_success_rate
from icarl.plots import learning_curve
from icarl.recording import (Recorder, Resume, check_record_every, check_record_not_among, check_record_path,
                             recording_id_for)
from icarl.rigs import RIG_HELP, check_rig, drawn_geometry, make_rig, rig_difference, rig_identity
from icarl.robot import InitialConditions, Outcome, RigDisconnected
from icarl.run import LEARNER_STATE, LEARNING_CURVE, SUMMARY, check_run, setup
from icarl.sweep import Cell, CellResult, Settings, SweepStore, cell_named, run_seed
from icarl.task import Task
from icarl.trial import run_trial

CHECKPOINT_EVERY = 50
"""Trials between checkpoints on a simulated rig (every trial on a serial one)."""
CHECKPOINTS_AHEAD = 4
"""With a recording, the most checkpoints the run may have asked the writer
to sync before it waits for the oldest: the saved checkpoint is then never
more than this many checkpoint intervals behind the trials run. The
writer is the slower of the two, so a long run would otherwise leave it
further behind with every trial (hundreds of trials, which a SIGKILL
loses); a bound this loose is met only in long runs, which wait for the
writer at the end all the same."""


@dataclass
class TrainArgs:
    system: str = "indexed"
    size: int = 8
    case: int = 1
    trials: int = 500
    seed: int = 0
    rig: str = "kinematic"
    config: Path | None = None
    out: Path | None = None
    progress: bool = True
    record: Path | None = None
    record_every: int | None = None
    """With ``record``: keep the world view of every Nth trial (``None``: every trial)."""
    sweep_run: tuple[Path, str, int] | None = None
    """(sweep directory, cell name, run index): train that run of the sweep
    again, taking the system, size, case, trials, config and seeding from the
    sweep (:func:`sweep_run_of`), instead of ``system`` ... ``config``."""

    def run_dir(self) -> Path:
        """``--out``, or ``runs/SYSTEM-sizeN-caseN-seedN``, followed by the
        rig's kind unless it is the kinematic rig and by ``-trialsN`` unless
        N is the default: runs that differ in these get different
        directories. Runs that differ only in their config (or a serial
        robot's ``self_position``) meet in one, and the second is refused
        with a message naming what differs: give it ``--out``."""
        if self.out is not None:
            return Path(self.out)
        if self.sweep_run is not None:
            _, cell, run = self.sweep_run
            return Path("runs") / f"{cell}-run{run}-sweepseed{self.seed}"
        name = f"{self.system}-size{self.size}-case{self.case}-seed{self.seed}"
        kind = self.rig.split(":", 1)[0]
        if kind != "kinematic":
            name += f"-{kind}"
        if self.trials != TrainArgs.trials:
            name += f"-trials{self.trials}"
        return Path("runs") / name


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d = TrainArgs()
    p = subparsers.add_parser("train", help="train one learner for one run", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    # No argparse default for the flags a sweep run takes from its sweep (SUPPRESS:
    # absent unless given), so that --sweep-run can refuse them; _fields fills in TrainArgs'.
    none = argparse.SUPPRESS
    p.add_argument("--system", default=none, help=f"one of {', '.join(SYSTEMS)} (default {d.system})")
    p.add_argument("--size", type=int, default=none, help=f"units per input dimension, eta >= 2 (default {d.size})")
    p.add_argument("--case", type=int, default=none, help=f"simulation case, 1 or 2 (default {d.case})")
    p.add_argument("--trials", type=int, default=none, help=f"trials in the run (default {d.trials})")
    p.add_argument("--seed", type=int, default=none, help=f"seed of the run (default {d.seed})")
    p.add_argument("--rig", default=d.rig, help=f"rig to train on: {RIG_HELP} (default {d.rig})")
    p.add_argument("--config", type=path_arg, default=none, help="TOML file overriding the default config")
    p.add_argument("--sweep-run", nargs=3, metavar=("DIR", "CELL", "RUN"), default=None,
                   help="train run RUN (0-based) of cell CELL (e.g. case1-indexed-size08) of the sweep in DIR "
                        "again, on the kinematic rig: the same learner, starts and outcomes, now with --record "
                        "or for icarl render (the sweep gives the system, size, case, trials, seed and config)")
    p.add_argument("--out", type=path_arg,
                   help="run directory (default runs/SYSTEM-sizeN-caseN-seedN, or runs/CELL-runR-sweepseedS)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.add_argument("--record", type=path_arg, metavar="PATH.rrd",
                   help="also write a Rerun recording of the run to this file (file sink only)")
    p.add_argument("--record-every", type=int, default=None, metavar="N",
                   help="with --record, keep the world view of every Nth trial only (default 1: every trial)")
    p.set_defaults(handler=lambda ns: run_command(TrainArgs(**_fields(ns))))


SWEEP_GIVES = ("system", "size", "case", "trials", "seed", "config")
"""The flags that ``--sweep-run`` takes from the sweep, and so refuses."""


def _fields(ns: argparse.Namespace) -> dict:
    if ns.sweep_run is not None:
        given = [name for name in SWEEP_GIVES if hasattr(ns, name)]
        if given:
            raise UserError("--sweep-run takes the system, size, case, trials, seed and config from its sweep; "
                            "it takes no " + ", ".join(f"--{name}" for name in given))
        directory, cell, run = ns.sweep_run
        try:
            directory = path_arg(directory)
        except argparse.ArgumentTypeError as err:
            raise UserError(f"--sweep-run DIR: {err}") from None
        try:
            ns.sweep_run = (directory, cell, int(run))
        except ValueError:
            raise UserError(f"--sweep-run RUN must be a run index (0, 1, ...), got {run!r}") from None
    d = TrainArgs()
    return {k: getattr(ns, k, getattr(d, k)) for k in TrainArgs.__dataclass_fields__}


@dataclass(frozen=True)
class SweepRun:
    """Run ``run`` of ``cell`` of the sweep in ``directory``, whose settings
    are ``settings``; ``saved`` is the cell's file, ``None`` if the sweep has
    not saved that cell."""

    directory: Path
    cell: Cell
    run: int
    settings: Settings
    saved: CellResult | None

    def seed(self) -> np.random.SeedSequence:
        """The run's seeding, as the sweep seeded it (:func:`icarl.sweep.run_seed`)."""
        return run_seed(self.settings.seed, self.cell, self.run)

    def identity(self) -> dict:
        return {"sweep_seed": self.settings.seed, "cell": self.cell.name, "run": self.run}


def sweep_run_of(args: TrainArgs) -> tuple[TrainArgs, SweepRun]:
    """``args`` with the system, size, case, trials and seed of its
    ``sweep_run``, and that run; a :class:`UserError` naming what is wrong."""
    directory, name, run = args.sweep_run
    if args.config is not None:
        raise UserError("--sweep-run takes its config from the sweep; it takes no --config")
    if not args.rig == "kinematic":
        raise UserError(f"--sweep-run trains on the kinematic rig, as the sweep did, not --rig {args.rig}")
    store = SweepStore(check_lookup(directory, "sweep directory", "read"))
    settings = store.load_settings()
    if settings is None:
        raise UserError(f"--sweep-run: {directory} holds no sweep (no sweep.json)")
    cell = cell_named(name)
    if cell is None:
        raise UserError(f"--sweep-run: {name!r} is not a cell name (those look like case1-indexed-size08)")
    try:
        check_run(cell.system, cell.size, cell.case, settings.seed)
    except UserError as err:
        raise UserError(f"--sweep-run: cell {name}: {str(err).replace('--', '')}") from None
    if cell.system not in settings.configs:
        raise UserError(f"--sweep-run: the sweep in {directory} ran no {cell.system} cells")
    if not 0 <= run < settings.runs:
        raise UserError(f"--sweep-run: the sweep in {directory} ran runs 0..{settings.runs - 1} of each cell, "
                        f"not {run}")
    saved = store.load(cell, settings) if store.has(cell) else None  # damage is named before the run, not after
    args = dataclasses.replace(args, system=cell.system, size=cell.size, case=cell.case, trials=settings.trials,
                               seed=settings.seed, sweep_run=(Path(directory), name, run))
    return args, SweepRun(Path(directory), cell, run, settings, saved)


def compare_with_sweep(sweep: SweepRun, summary: dict) -> tuple[bool | None, str]:
    """Whether the run gave its sweep's outcomes and lengths (those of its
    cell file; ``None`` if the sweep has not saved that cell), and a line
    saying so."""
    where = f"run {sweep.run} of {sweep.cell.name} in {sweep.directory}"
    if sweep.saved is None:
        return None, (f"icarl train: {sweep.directory} holds no file for {sweep.cell.name} (not computed yet, or "
                      "not among that sweep's cells): nothing to compare with")
    if (sweep.saved.successes[sweep.run].tolist() == summary["successes"]
            and sweep.saved.lengths[sweep.run].tolist() == summary["lengths"]):
        return True, f"icarl train: the same successes and trial lengths as {where}"
    why = "" if sweep.settings.numerics == NUMERICS else (
        f" (that sweep is of numerics version {sweep.settings.numerics}, this icarl's is {NUMERICS})")
    return False, f"icarl train: the successes or trial lengths differ from {where}{why}; exit status 1"


def load_kernels(task: Task, learner: Learner, config: Config, say: bool) -> None:
    """Compile (or load from numba's cache) the kernels a trial calls, with
    a scratch trial of a copy of the learner on a kinematic rig, so that the
    progress bar's first trial, its ETA and the run's elapsed time leave
    the compilation out. ``say``: tell a first run why it waits."""
    from icarl import trial  # not this module's name for run_trial, which counts the run's trials in tests
    from sim.jit import cache_is_cold, compiling
    from sim.kinematic import KinematicRig

    if say and cache_is_cold():
        print("icarl train: compiling the kernels (the first run only; they are cached)", file=sys.stderr)
    with compiling():
        trial.run_trial(KinematicRig(task, config.kinematic), copy.deepcopy(learner), task,
                        InitialConditions(0.0, 0.0))


RUN_FILES = (SUMMARY, LEARNER_STATE, LEARNING_CURVE, checkpoint.PROGRESS, *checkpoint.SLOTS, LOCK_NAME)
"""The files a run writes in its directory."""


def validate(args: TrainArgs) -> None:
    check_run(args.system, args.size, args.case, args.seed)
    if args.trials < 1:
        raise UserError(f"--trials must be at least 1, got {args.trials}")
    check_rig(args.rig)
    if args.record_every is not None:
        check_record_every(args.record_every)
    if args.record is None and args.record_every is not None:
        raise UserError("--record-every needs --record PATH.rrd (it chooses which trials the recording keeps)")
    if args.record is not None:
        check_record_not_among(args.record, args.run_dir(), RUN_FILES)
        check_record_path(args.record)  # whose recording it holds is checked once the config is read


def train(args: TrainArgs, sweep: SweepRun | None = None) -> dict:
    """Run the training described by ``args``; return the summary written.
    A run of a sweep (``args.sweep_run``) may come with its
    :func:`sweep_run_of` already made (``args`` and ``sweep``)."""
    if args.sweep_run is not None and sweep is None:
        args, sweep = sweep_run_of(args)
    validate(args)
    config = sweep.settings.configs[args.system] if sweep else Config.load(args.config, args.system)
    check_model(args.rig, config)  # before anything is created
    identity = run_identity(args, config, sweep)
    out = check_lookup(args.run_dir())
    refuse_others_output(out, "train")
    read_finished_run(out, identity)  # the same run again is recomputed, identically
    if args.record is not None:  # after the refusals: it may put an earlier file aside
        # the id before the digest (a sweep run is newer than that)
        earlier = None if sweep else f"train-{args.system}-size{args.size}-case{args.case}-seed{args.seed}-{args.rig}"
        check_record_path(args.record, recording_id_for("train", identity), earlier_id=earlier)
    with locked_output_dir(out):  # a second run would resume off this one's checkpoints and write over it
        remove_stale_temporaries(out, RUN_FILES.__contains__)
        return _train(args, config, identity, out, sweep.seed() if sweep else args.seed)


def _train(args: TrainArgs, config: Config, identity: dict, out: Path,
           seed: int | np.random.SeedSequence) -> dict:
    """The run of :func:`train`, in its locked directory ``out``; ``seed``
    seeds the learner and the initial conditions (:func:`icarl.run.setup`)."""
    task, learner, initial_rng = setup(args.system, args.size, args.case, config, seed)
    try:
        resumed = checkpoint.load(out, identity)
    except ValueError as err:
        raise UserError(str(err)) from None
    progress = checkpoint.Progress()
    if resumed is not None:
        learner, progress = resumed
        progress.resumes += 1
        initial_rng.bit_generator.state = progress.rng_state
        print(f"icarl train: resuming {out} after {len(progress.outcomes)} of {args.trials} trials", file=sys.stderr)
    outcomes, lengths = progress.outcomes, progress.lengths
    completed = completed_successes(outcomes).tolist()  # grown as trials finish, for the progress bar
    every = 1 if args.rig.startswith("serial:") else CHECKPOINT_EVERY
    # before the rig and the recording writer exist: a Ctrl-C in a first run's
    # compile leaves nothing open (no robot, no writer) to wind down
    load_kernels(task, learner, config, args.progress)
    rig = make_rig(args.rig, task, config, seed=args.seed)
    if resumed is not None and progress.rig_rng_state is not None and rig.random_state() is not None:
        rig.set_random_state(progress.rig_rng_state)  # the sensor noise goes on where it stopped
    recorder = None
    if args.record is not None:
        resume = None
        if resumed is not None:
            resume = Resume.set_aside(Path(args.record), outcomes, lengths)
            if resume.previous is None and outcomes:
                print(f"icarl train: {args.record} holds no earlier recording of this run; the recording starts "
                      f"at trial {len(outcomes)}", file=sys.stderr)
        else:
            Resume.aside(Path(args.record)).unlink(missing_ok=True)  # left by another run
        recorder = Recorder(args.record, task, learner=learner, record_every=args.record_every or 1,
                            # the world view is ground truth, which a serial robot (protocol v1) does not report
                            world=not args.rig.startswith("serial:"),
                            geometry=drawn_geometry(args.rig, rig, config),
                            recording_id=recording_id_for("train", identity),
                            resume=resume)
    started = time.perf_counter() - progress.elapsed_s
    bar = tqdm(total=args.trials, initial=len(outcomes), unit="trial", disable=not args.progress, dynamic_ncols=True,
               mininterval=0.5, desc=f"{args.system} size {args.size} case {args.case}")

    # With a recording, a checkpoint is written only once the recording holds
    # every trial it does, so that a resume finds them all. Rather than wait
    # for the writer, the run copies the checkpoint, asks the writer to sync,
    # and goes on; the copy is written when the writer answers (a few trials
    # later, or at the first checkpoint, once the writer has started). A
    # writer CHECKPOINTS_AHEAD checkpoints behind is waited for.
    waiting: collections.deque[tuple[int, Learner, checkpoint.Progress]] = collections.deque()

    def snapshot(rng_state: dict, rig_rng_state: dict | None = None) -> checkpoint.Progress:
        """The progress so far, with the generators' states: the trials'
        ``rng_state``, and the rig's (its current one unless given)."""
        return dataclasses.replace(progress, outcomes=list(outcomes), lengths=list(lengths), rng_state=rng_state,
                                   rig_rng_state=rig.random_state() if rig_rng_state is None else rig_rng_state,
                                   elapsed_s=time.perf_counter() - started)

    def save_checkpoint(rng_state: dict) -> None:
        """Checkpoint the run so far (see above). With a recording, a run
        :data:`CHECKPOINTS_AHEAD` checkpoints ahead of its writer waits for
        the oldest."""
        if recorder is None:
            checkpoint.save(out, identity, learner, snapshot(rng_state))
        else:
            waiting.append((recorder.request_sync(), copy.deepcopy(learner), snapshot(rng_state)))
            if len(waiting) > CHECKPOINTS_AHEAD:
                recorder.wait_synced(waiting[0][0])
            save_synced()

    def save_synced() -> None:
        """Write the checkpoints whose trials the recording now holds."""
        answered = recorder.synced()
        while waiting and waiting[0][0] <= answered:
            _, state, done = waiting.popleft()
            checkpoint.save(out, identity, state, done)

    def sync_recording() -> BaseException | None:
        """Wait for the writer to hold every trial so far, before the
        checkpoint of where the run stopped. A failed recording, or a second
        Ctrl-C while waiting (the writer, which ignores Ctrl-C, goes on to
        write what it was sent, after the run has stopped), is returned, to
        be reported once the checkpoint is written all the same."""
        if recorder is None:
            return None
        waiting.clear()  # older than the checkpoint to come
        try:
            recorder.sync()
        except (UserError, KeyboardInterrupt) as err:
            return err
        return None

    def save_checkpoint_now(rng_state: dict, rig_rng_state: dict | None = None) -> None:
        nonlocal saved
        checkpoint.save(out, identity, learner, snapshot(rng_state, rig_rng_state))
        saved = True

    undone = 0  # aborted trials undone when the robot was lost
    saved = False  # the run stopped early, and the checkpoint of where it stopped is written
    try:
        with rig, bar, recorder or contextlib.nullcontext():
            running = False  # a trial under way: undone if interrupted
            streak = None  # (trials before the aborted ones just booked, generators' and learner's states then)
            try:  # around the whole loop, so that a Ctrl-C between two trials is caught too
                for _ in range(len(outcomes), args.trials):
                    before, rig_before = initial_rng.bit_generator.state, rig.random_state()
                    learned = learner.copy_state()
                    running = True
                    hook = recorder.trial_hook(rig) if recorder is not None else None
                    result = run_trial(rig, learner, task, task.sample_initial(initial_rng), on_step=hook)
                    with ctrl_c_deferred():  # the trial's bookkeeping is done whole
                        outcomes.append(result.outcome)
                        lengths.append(result.steps)
                        running = False
                        if result.outcome is Outcome.ABORTED:
                            tqdm.write(f"icarl train: trial {len(outcomes) - 1} aborted: "
                                       f"{result.message or 'no reason given'}", file=sys.stderr)
                            streak = streak or (len(outcomes) - 1, before, rig_before, learned)
                        else:
                            streak = None
                        if recorder is not None:
                            recorder.end_trial(result)
                        if len(outcomes) % every == 0 and len(outcomes) < args.trials:
                            save_checkpoint(initial_rng.bit_generator.state)
                        elif waiting:
                            save_synced()
                        if result.outcome is not Outcome.ABORTED:
                            completed.append(int(result.outcome is Outcome.SUCCESS))
                            rate = ultimate_success_rate(np.array(completed[-ULTIMATE_WINDOW:]))
                            bar.set_postfix_str(f"success(last {ULTIMATE_WINDOW})={rate:.2f}", refresh=False)
                        bar.update()
                if streak is not None:
                    rig.confirm_alive()  # aborted last trials: lost, or final
            except BaseException as err:
                # Ctrl-C, a lost robot, a failed recording: keep the run for
                # a resume. A trial under way is undone (even one the
                # learner has just learned from) and drawn again on resume.
                # A lost robot also undoes the aborted trials just before
                # it: a robot that went quiet aborts trials until the abort
                # limit calls it lost, and they are that outage, not trials
                # (the learner did not learn from them). Not when the rig
                # says they were trials it could not run (``replay``).
                try:
                    problem = sync_recording()
                    # Written whole: a second Ctrl-C (an impatient user, a
                    # scheduler's TERM then INT) takes effect once it is.
                    with ctrl_c_deferred():
                        if running:
                            learner.restore_state(learned)
                        if isinstance(err, RigDisconnected) and err.replay and streak is not None:
                            undone = len(outcomes) - streak[0]
                            del outcomes[streak[0]:], lengths[streak[0]:]
                            learner.restore_state(streak[3])  # as learned, with the state log of then
                            save_checkpoint_now(streak[1], streak[2])
                        elif running:
                            save_checkpoint_now(before, rig_before)
                        else:
                            save_checkpoint_now(initial_rng.bit_generator.state)
                    if problem is not None:
                        raise problem
                except UserError:
                    pass  # a failed recording: the interruption is what to report
                except KeyboardInterrupt:  # Ctrl-C again while waiting for the writer: stop now
                    if recorder is not None:
                        recorder.close(wait=False)
                raise
            if recorder is not None:
                try:
                    recorder.close()
                except BaseException:
                    # the last trials' recording failed (a full disk), or Ctrl-C
                    # while the writer caught up: keep every trial for a resume
                    with ctrl_c_deferred():
                        checkpoint.save(out, identity, learner, snapshot(initial_rng.bit_generator.state))
                        saved = True
                    raise
    except KeyboardInterrupt:
        if not saved:
            raise
        raise KeyboardInterrupt(f"{_finished(len(outcomes))} and the learner saved in {out}; "
                                "rerun the same command to resume") from None
    except RigDisconnected as err:
        again = (f" ({undone} aborted trial{'s' if undone > 1 else ''} before it will be run again)"
                 if undone else "")
        raise UserError(f"{err}; {_finished(len(outcomes))} and the learner saved in {out}{again}; "
                        "rerun the same command to resume") from None
    elapsed = time.perf_counter() - started
    # every trial is done: checkpoint them all, since Ctrl-C could still stop what follows
    checkpoint.save(out, identity, learner, snapshot(initial_rng.bit_generator.state))
    try:
        successes = np.array([o is Outcome.SUCCESS for o in outcomes], dtype=int)
        learner.save(out / LEARNER_STATE)
        name = "baseline" if args.system == "baseline" else f"{args.system} ICARL"
        learning_curve(out / LEARNING_CURVE, successes, np.array(lengths),
                       title=f"{name} size {args.size}, case {args.case}, " + (
                           f"run {args.sweep_run[2]} of a sweep of seed {args.seed}" if args.sweep_run
                           else f"seed {args.seed}"))
        completed = np.array(completed, dtype=int)
        summary = {
            # None (JSON null) when every trial was aborted: there is no rate
            "ultimate_success_rate": ultimate_success_rate(completed) if completed.size else None,
            "system": args.system,
            "size": args.size,
            "case": args.case,
            "trials": args.trials,
            "seed": identity["seed"],
            "rig": args.rig,
            "outcomes": [o.name.lower() for o in outcomes],
            "successes": successes.tolist(),
            "lengths": lengths,
            "aborted": len(outcomes) - completed.size,
            "elapsed_s": round(elapsed, 3),
            "version": __version__,
            "numerics": NUMERICS,
            "config": config.to_dict(),
        }
        for key in ("model_sha256", "noise_seed", "sweep_run"):
            if key in identity:
                summary[key] = identity[key]
        if progress.resumes:
            summary["resumes"] = progress.resumes
        write_json(out / SUMMARY, summary)
    except KeyboardInterrupt:  # the checkpoint holds every trial: a rerun writes the files
        raise KeyboardInterrupt(f"all {len(outcomes)} trials and the learner saved in {out}, the run's files not "
                                "all written; rerun the same command to write them") from None
    checkpoint.remove(out)
    return summary


def _finished(trials: int) -> str:
    return f"{trials} finished trial{'' if trials == 1 else 's'}"


def run_identity(args: TrainArgs, config: Config, sweep: SweepRun | None = None) -> dict:
    """What a checkpoint must agree on to be resumed by this command (the
    rig's kind, not its port: a robot may come back on another device
    (:func:`icarl.rigs.rig_identity`); on the MuJoCo rig, the model file's
    contents as well as its name). A run of a sweep (``sweep``) has no
    seed of its own but its place in the sweep."""
    identity = {"system": args.system, "size": args.size, "case": args.case,
                "seed": None if sweep else args.seed,
                "trials": args.trials, "rig": rig_identity(args.rig), "config": config.to_dict(),
                "numerics": NUMERICS}
    if sweep is not None:
        identity["sweep_run"] = sweep.identity()
    if args.rig == "mujoco":
        identity["model_sha256"] = rig_model_digest(args.rig, config)
        if config.mujoco.noise.enabled:
            identity["noise_seed"] = NOISE_SEED
    return identity


NOISE_SEED = "mujoco.noise.seed and the run's seed"
"""What seeds a MuJoCo run's sensor noise, in its identity: runs made when
``mujoco.noise.seed`` alone did (every run drew the same noise) lack it, and
are not resumed or reused as runs of this one."""


def read_finished_run(out: Path, identity: dict) -> dict | None:
    """The summary of the finished run in ``out`` if it is the run
    ``identity`` describes (:func:`run_identity`); ``None`` if ``out`` holds
    no finished run. A :class:`UserError` if its ``summary.json`` cannot be
    read or is of another experiment: replacing it is the user's call."""
    path = out / SUMMARY
    if path.exists() and not path.is_file():  # found now, not once the run is done and cannot write it
        raise UserError(f"{path} is not a file: remove it, or give another --out")
    if not path.is_file():
        return None
    try:
        summary = read_json_object(path)
    except ValueError as err:
        raise UserError(f"{path} is not a run summary ({err}): delete it, or give another --out") from None
    theirs = {key: summary.get(key) for key in identity}
    if isinstance(theirs.get("rig"), str):
        theirs["rig"] = rig_identity(theirs["rig"])
    earlier = checkpoint.unrecorded({key: theirs[key] for key in identity if key in summary}, identity)
    if earlier:
        raise UserError(f"{out} holds a run made by an earlier icarl, which did not record the "
                        f"{', '.join(earlier)}: it cannot be reused; give another --out, or delete {path}")
    differ = [IDENTITY_NAMES.get(key, key) for key in identity if theirs[key] != identity[key]]
    if differ:
        verb = "differs" if len(differ) == 1 else "differ"
        raise UserError(f"{out} holds a finished run of another experiment ({', '.join(differ)} {verb}"
                        f"{rig_difference(theirs.get('rig'), identity.get('rig'))}"
                        f"{config_difference(theirs.get('config'), identity.get('config'))}): "
                        f"give another --out, or delete {path}")
    return summary


def check_model(rig: str, config: Config) -> None:
    """On the MuJoCo rig, a model file that cannot be read is reported as
    such before a run or its comparison with earlier runs begins."""
    if rig == "mujoco" and rig_model_digest(rig, config) is None:
        from sim.truck_physics import missing_model, model_file_problem, packaged_model

        raise UserError(model_file_problem(config.mujoco.model or packaged_model())
                        or f"MuJoCo model not found: {missing_model(config.mujoco.model)}")


def rig_model_digest(rig: str, config: Config) -> str | None:
    """The model file's SHA-256 that runs on ``rig`` record (the MuJoCo rig's
    MJCF; ``None`` for rigs without a model file)."""
    if rig != "mujoco":
        return None
    from sim.truck_physics import model_digest

    return model_digest(config.mujoco.model)


def run_command(args: TrainArgs) -> int:
    sweep = None
    if args.sweep_run is not None:
        args, sweep = sweep_run_of(args)  # the trials and the run directory are the sweep's
    summary = train(args, sweep)
    completed = args.trials - summary["aborted"]
    over = f"last {min(ULTIMATE_WINDOW, completed)} of {args.trials} trials"
    if summary["aborted"]:
        over = f"last {min(ULTIMATE_WINDOW, completed)} of {completed} completed trials; {summary['aborted']} aborted"
    rate = summary["ultimate_success_rate"]
    shown = "none, every trial was aborted (the learner learned nothing)" if rate is None else f"{rate:.3f} ({over})"
    print(f"ultimate success rate: {shown}; run written to {args.run_dir()}")
    if rate is None:
        return 1  # the run is kept, but it is no result: a script must not take it for one
    if sweep is not None:
        matched, line = compare_with_sweep(sweep, summary)
        print(line, file=sys.stderr)
        if matched is False:
            return 1
    return 0
