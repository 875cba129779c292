"""``icarl fidelity``: the MuJoCo rig (noise off) against the kinematic rig.

Both rigs start from identical initial conditions and get identical steering.

**Open loop.** Five steering sequences (``straight``, ``left``, ``right``,
``alternating`` bang-bang, seeded ``random`` bang-bang), each backing and
driving forward, for ``--duration`` seconds or until either rig jackknifes
(|hitch| > 90 deg). Run twice on the MuJoCo side: with ideal actuators
(``ideal``: the steering setpoint moves instantly) and with the configured
servo (``servo``: slew-limited). Per maneuver: ``hitch_rms_deg``,
``position_rmse_in`` and ``max_position_error_in`` (trailer reference point),
``divergence_time_s`` (first time the hitch error exceeds ``--hitch-tol``
degrees or the position error ``--position-tol`` inches; ``null`` if never),
``duration_s`` (of the steps both traces ran), ``steps_run`` (the steps
each rig ran, kinematic then MuJoCo), the series ``position_error_in`` and ``hitch_error_deg``
(one value per control period), and ``max_lateral_slip_in_s`` (sideways speed of the truck's
rear axle, sampled each period: the wheels' slip, zero in the kinematic model). Backing is unstable, so the divergence time is the figure
to read there.

**Closed loop.** A learner trained on the kinematic rig (``icarl.fast``) is
frozen and runs ``--trials`` trials on each rig from the same initial
conditions: success rates, mean trial lengths, and the fraction of trials
whose outcome agrees.

Writes ``fidelity.json`` and ``fidelity.png`` (trailer paths overlaid) into
``--out``, atomically; the JSON records what made it (icarl's version and
numerics, ``--seed``, the config, the model file's SHA-256) beside the
metrics. With ``--record PATH.rrd`` the closed-loop trials also
go into a Rerun recording, both rigs overlaid in the world view in two
colours (``world/kinematic/...``, ``world/mujoco/...``), trial k of one rig
beside trial k of the other.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from icarl.config import Config
from icarl.errors import UserError
from icarl.io import (atomic_path, check_lookup, locked_output_dir, path_arg, refuse_others_output,
                      remove_stale_temporaries, write_json)
from icarl.outline import BodyGeometry
from icarl import NUMERICS, __version__
from icarl.recording import Recorder, Track, check_record_not_among, check_record_path, recording_id_for
from icarl.robot import InitialConditions, Outcome, Rig
from icarl.run import check_run, setup
from icarl.task import Case, Task
from icarl.trial import run_trial
from icarl.train import check_model, rig_model_digest

MANEUVERS = ("straight", "left", "right", "alternating", "random")
DIRECTIONS = {"backing": -1.0, "forward": 1.0}
JACKKNIFE_DEG = 90.0
ALTERNATE_EVERY = 10
"""Periods between switches of the alternating sequence (0.5 s)."""
MAX_DURATION_S = 3600.0
"""The longest open-loop comparison: an hour of rig time (72,000 periods at
the default 0.05 s; 1e9 s asked for 149 GiB)."""


@dataclass
class FidelityArgs:
    out: Path = Path("runs/fidelity")
    duration: float = 10.0
    trials: int = 100
    train_trials: int = 1000
    system: str = "indexed"
    size: int = 8
    case: int = 1
    seed: int = 0
    hitch_tol: float = 2.0
    position_tol: float = 1.0
    config: Path | None = None
    figure: bool = True
    record: Path | None = None
    progress: bool = True


def steering_sequence(name: str, steps: int, angle: float, rng: np.random.Generator) -> np.ndarray:
    """The open-loop steering angles (radians) of maneuver ``name``."""
    if name == "straight":
        return np.zeros(steps)
    if name == "left":
        return np.full(steps, angle)
    if name == "right":
        return np.full(steps, -angle)
    if name == "alternating":
        return np.where((np.arange(steps) // ALTERNATE_EVERY) % 2 == 0, angle, -angle)
    if name == "random":
        out, k = np.empty(steps), 0
        while k < steps:  # hold a random sign for 1..20 periods
            hold = int(rng.integers(1, 21))
            out[k:k + hold] = angle if rng.random() < 0.5 else -angle
            k += hold
        return out
    raise ValueError(f"unknown maneuver {name!r}")


def open_loop_task(task: Task, speed: float) -> Task:
    """``task`` at ``speed`` with no goal, no goal bound and no step cap: a
    trial ends only when the hitch passes the jackknife angle."""
    case = Case(0, task.case.hitch_range_deg, task.case.goal_range_deg, JACKKNIFE_DEG, None)
    return Task(case, dataclasses.replace(task.config, speed=speed, max_steps=10**9, goal_radius=1e-9))


def trace(rig: Rig, initial: InitialConditions, steering: np.ndarray) -> np.ndarray:
    """Drive ``rig`` open loop; rows (time step, trailer x, trailer y, hitch,
    lateral slip in/s of the truck's rear axle: 0 where the rig has no
    physics), until the sequence ends or the trial does."""
    rows = []
    obs = rig.reset(initial)
    if obs.outcome is Outcome.ABORTED:  # the MuJoCo rig's settle diverged
        raise UserError(f"fidelity run aborted: {obs.message}")
    physics = getattr(rig, "physics", None)
    for k in range(len(steering) + 1):
        pose = rig.pose()
        slip = physics.lateral_slip() if physics is not None else 0.0
        rows.append((obs.step, pose.trailer_x, pose.trailer_y, pose.hitch_angle, slip))
        if obs.outcome.ended or k == len(steering):
            break
        obs = rig.step(float(steering[k]))
        if obs.outcome is Outcome.ABORTED:
            raise UserError(f"fidelity run aborted: {obs.message}")
    return np.array(rows)


def compare(a: np.ndarray, b: np.ndarray, period: float, hitch_tol: float, position_tol: float) -> dict:
    """Metrics of trace ``b`` against reference trace ``a`` over their common steps."""
    n = min(len(a), len(b))
    hitch_err = np.degrees(np.abs(np.angle(np.exp(1j * (a[:n, 3] - b[:n, 3])))))
    pos_err = np.hypot(a[:n, 1] - b[:n, 1], a[:n, 2] - b[:n, 2])
    out = (hitch_err > hitch_tol) | (pos_err > position_tol)
    return {
        "hitch_rms_deg": float(np.sqrt(np.mean(hitch_err**2))),
        "position_rmse_in": float(np.sqrt(np.mean(pos_err**2))),
        "max_position_error_in": float(pos_err.max()),
        "max_hitch_error_deg": float(hitch_err.max()),
        # (rounded to the ns: 106 periods of 0.05 s are 5.300000000000001 s in floats)
        "divergence_time_s": round(float(np.argmax(out) * period), 9) if out.any() else None,
        "max_lateral_slip_in_s": float(np.abs(b[:n, 4]).max()),
        # The error over time, one value per control period from step 0.
        "position_error_in": np.round(pos_err, 5).tolist(),
        "hitch_error_deg": np.round(hitch_err, 5).tolist(),
        "duration_s": round(float((n - 1) * period), 9),
        # Steps each trace ran (reference, compared) before its jackknife or the
        # sequence's end: the comparison stops at the shorter.
        "steps_run": [int(a[-1, 0]), int(b[-1, 0])],
    }


def open_loop(config: Config, task: Task, args: FidelityArgs) -> tuple[dict, dict]:
    """Metrics per actuator model and maneuver, and the traces for the figure."""
    from sim.kinematic import KinematicRig
    from sim.mujoco_rig import MujocoRig

    period = task.config.control_period
    steps = int(round(args.duration / period))
    initial = InitialConditions(0.0, 0.0)
    metrics: dict = {"ideal": {}, "servo": {}}
    traces: dict = {}
    bar = tqdm(total=len(DIRECTIONS) * len(MANEUVERS), unit="maneuver", desc="open loop",
               disable=not args.progress, dynamic_ncols=True, mininterval=0.5)
    for direction, sign in DIRECTIONS.items():
        t = open_loop_task(task, sign * abs(task.config.speed))
        kin = KinematicRig(t, config.kinematic)
        rigs = {}
        for actuators in ("ideal", "servo"):
            mc = copy.deepcopy(config.mujoco)
            mc.noise.enabled = False
            if actuators == "ideal":
                mc.slew_rate_deg_s = math.inf
            rigs[actuators] = MujocoRig(t, mc)
        for name in MANEUVERS:
            rng = np.random.default_rng(np.random.SeedSequence([args.seed, MANEUVERS.index(name)]))
            seq = steering_sequence(name, steps, t.steering_angle, rng)
            key = f"{direction}_{name}"
            ref = trace(kin, initial, seq)
            traces[key] = {"kinematic": ref}
            for actuators, rig in rigs.items():
                tr = trace(rig, initial, seq)
                traces[key][actuators] = tr
                metrics[actuators][key] = compare(ref, tr, period, args.hitch_tol, args.position_tol)
            bar.update()
        for rig in rigs.values():
            rig.close()
    bar.close()
    return metrics, traces


def closed_loop(config: Config, args: FidelityArgs) -> dict:
    """A frozen learned policy on both rigs from identical initial conditions."""
    from icarl.fast import run_fast
    from icarl.rigs import make_rig

    task, learner, initial_rng = setup(args.system, args.size, args.case, config, args.seed)
    outcomes, _ = run_fast(learner, task, task.sample_initials(initial_rng, args.train_trials), config.kinematic)
    learner.learning = False
    trained_rate = float(np.mean(outcomes[-min(100, len(outcomes)):] == int(Outcome.SUCCESS)))
    initials = task.sample_initials(initial_rng, args.trials)
    mc = copy.deepcopy(config)
    mc.mujoco.noise.enabled = False
    names = ("kinematic", "mujoco")
    results: dict[str, list] = {name: [] for name in names}
    tracks = [Track(name) for name in names]
    recorder = None
    if args.record is not None:
        recorder = Recorder(args.record, task, labels=names,
                            geometry=BodyGeometry(wheelbase=config.kinematic.wheelbase),
                            recording_id=recording_id(args, config))
    with contextlib.ExitStack() as stack:
        rigs = [stack.enter_context(make_rig(name, task, mc)) for name in names]
        if recorder is not None:
            stack.enter_context(recorder)
        bar = stack.enter_context(tqdm(initials, unit="trial", desc="closed loop", disable=not args.progress,
                                       dynamic_ncols=True, mininterval=0.5))
        for k, row in enumerate(bar):
            for name, rig, track in zip(names, rigs, tracks):
                track.clear()
                hook = (lambda obs, track=track, rig=rig: track.record(obs, rig)) if recorder else None
                results[name].append(run_trial(rig, learner, task, InitialConditions(*row), on_step=hook))
            if recorder is not None:
                recorder.log_world(k, tracks)  # both rigs overlaid, trial k
    out: dict = {"system": args.system, "size": args.size, "case": args.case, "train_trials": args.train_trials,
                 "trained_success_rate_last_100": trained_rate, "trials": args.trials}
    for name, trials in results.items():
        success = np.array([r.outcome is Outcome.SUCCESS for r in trials])
        lengths = np.array([r.steps for r in trials])
        out[name] = {
            "success_rate": float(success.mean()),
            "mean_length": float(lengths.mean()),
            "mean_success_length": float(lengths[success].mean()) if success.any() else None,
            "aborted": int(sum(r.outcome is Outcome.ABORTED for r in trials)),
        }
    agree = [a.outcome is b.outcome for a, b in zip(results["kinematic"], results["mujoco"])]
    out["outcome_agreement"] = float(np.mean(agree))
    out["success_rate_difference_pp"] = 100.0 * (out["mujoco"]["success_rate"] - out["kinematic"]["success_rate"])
    return out


def figure(path: Path, traces: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(traces)
    fig, axes = plt.subplots(2, len(MANEUVERS), figsize=(3.2 * len(MANEUVERS), 6.4))
    for ax, key in zip(axes.flat, keys):
        styles = {"kinematic": ("k", "-", "kinematic"), "ideal": ("tab:blue", "--", "MuJoCo, ideal steering"),
                  "servo": ("tab:orange", ":", "MuJoCo, slew-limited servo")}
        for name, tr in traces[key].items():
            colour, line, label = styles[name]
            ax.plot(tr[:, 1], tr[:, 2], color=colour, linestyle=line, label=label, linewidth=1.3)
        ax.set_title(key.replace("_", " "), fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    axes.flat[0].legend(fontsize=7, loc="best")
    fig.suptitle("trailer reference point paths (in), identical initial conditions and steering")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def validate(args: FidelityArgs) -> None:
    check_run(args.system, args.size, args.case, args.seed)
    if args.trials < 0:
        raise UserError(f"--trials must be non-negative, got {args.trials}")
    if args.train_trials < 1:
        raise UserError(f"--train-trials must be at least 1, got {args.train_trials}")
    if not 0 < args.duration <= MAX_DURATION_S:
        raise UserError(f"--duration must be positive and at most {MAX_DURATION_S:.0f} s, got {args.duration}")
    if not (args.hitch_tol > 0 and args.position_tol > 0):
        raise UserError("--hitch-tol and --position-tol must be positive")
    if args.record is not None:
        if args.trials < 1:
            raise UserError("--record needs --trials of at least 1: it records the closed-loop trials")
        check_record_not_among(args.record, args.out, ("fidelity.json", "fidelity.png"))
        check_record_path(args.record)  # whose recording it holds is checked once the config is read


def check_geometry(config: Config) -> None:
    """The comparison is of one truck on two rigs: refuse a ``[kinematic]``
    wheelbase or trailer length other than the MuJoCo model's."""
    from sim.truck_physics import TruckPhysics

    physics = TruckPhysics.load(config.mujoco.model, config.mujoco.timestep)
    try:
        for name, model_value in (("wheelbase", physics.wheelbase()), ("trailer_length", physics.trailer_length())):
            value = getattr(config.kinematic, name)
            if not math.isclose(value, model_value, rel_tol=1e-4):
                raise UserError(f"kinematic.{name} is {value:g} in but the MuJoCo model's is {model_value:.6g} in: "
                                f"the comparison needs one truck on both rigs (set kinematic.{name} = "
                                f"{model_value:.6g}, or give a model of that size)")
    finally:
        physics.free()


def recording_id(args: FidelityArgs, config: Config) -> str:
    """The recording id of this comparison: what makes its closed-loop
    trials what they are, digested (:func:`icarl.recording.recording_id_for`)."""
    identity = {"system": args.system, "size": args.size, "case": args.case, "seed": args.seed,
                "trials": args.trials, "train_trials": args.train_trials, "config": config.to_dict(),
                "numerics": NUMERICS, "model_sha256": rig_model_digest("mujoco", config)}
    return recording_id_for("fidelity", identity)


def fidelity(args: FidelityArgs) -> dict:
    """Run the comparison; write and return the report."""
    validate(args)
    config = Config.load(args.config, args.system)
    period = config.task.control_period
    if round(args.duration / period) < 1:  # no step: both rigs would agree perfectly, on nothing
        raise UserError(f"--duration {args.duration:g} s rounds to no whole control period ({period:g} s): "
                        "the maneuvers would run no step")
    check_model("mujoco", config)
    check_geometry(config)
    refuse_others_output(check_lookup(args.out), "fidelity")
    if args.record is not None:  # before the open-loop maneuvers: refused now, not minutes later
        earlier = f"fidelity-{args.system}-size{args.size}-case{args.case}-seed{args.seed}"  # before the digest
        check_record_path(args.record, recording_id(args, config), earlier_id=earlier)
    with locked_output_dir(args.out):  # a second comparison, or a run, would write beside this one
        remove_stale_temporaries(args.out, ("fidelity.json", "fidelity.png").__contains__)  # a killed one's
        return _fidelity(args, config)


def _fidelity(args: FidelityArgs, config: Config) -> dict:
    """The comparison of :func:`fidelity`, in its locked directory."""
    task = Task.for_case(args.case, config.task)
    metrics, traces = open_loop(config, task, args)
    report = {
        # what made it: the same command with these gives the same report
        "version": __version__,
        "numerics": NUMERICS,
        "seed": args.seed,
        "config": config.to_dict(),
        "model_sha256": rig_model_digest("mujoco", config),
        "tolerances": {"hitch_deg": args.hitch_tol, "position_in": args.position_tol},
        "duration_s": args.duration,
        "slew_rate_deg_s": config.mujoco.slew_rate_deg_s,
        "open_loop": metrics,
    }
    if args.trials > 0:
        report["closed_loop"] = closed_loop(config, args)
    if args.figure:
        figure(Path(args.out) / "fidelity.png", traces)
    else:  # an earlier comparison's figure would sit beside this report as if it were its own
        (Path(args.out) / "fidelity.png").unlink(missing_ok=True)
    write_json(Path(args.out) / "fidelity.json", report)
    return report


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d = FidelityArgs()
    p = subparsers.add_parser("fidelity", help="compare the MuJoCo rig with the kinematic rig",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=path_arg, default=d.out, help=f"output directory (default {d.out})")
    p.add_argument("--duration", type=float, default=d.duration, help=f"open-loop seconds (default {d.duration})")
    p.add_argument("--trials", type=int, default=d.trials, help=f"closed-loop trials per rig, 0: none (default {d.trials})")
    p.add_argument("--train-trials", type=int, default=d.train_trials,
                   help=f"kinematic training trials of the frozen policy (default {d.train_trials})")
    p.add_argument("--system", default=d.system, help=f"learner for the closed loop (default {d.system})")
    p.add_argument("--size", type=int, default=d.size, help=f"learner size (default {d.size})")
    p.add_argument("--case", type=int, default=d.case, help=f"case, 1 or 2 (default {d.case})")
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed (default {d.seed})")
    p.add_argument("--hitch-tol", type=float, default=d.hitch_tol, help=f"degrees (default {d.hitch_tol})")
    p.add_argument("--position-tol", type=float, default=d.position_tol, help=f"inches (default {d.position_tol})")
    p.add_argument("--config", type=path_arg, help="TOML file overriding the default config")
    p.add_argument("--no-figure", dest="figure", action="store_false", help="skip fidelity.png (and remove one an earlier comparison left in --out)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    p.add_argument("--record", type=path_arg, metavar="PATH.rrd",
                   help="write a Rerun recording of the closed-loop trials, both rigs overlaid (file sink only)")
    p.set_defaults(handler=lambda ns: run_command(
        FidelityArgs(**{k: getattr(ns, k) for k in FidelityArgs.__dataclass_fields__})))


def run_command(args: FidelityArgs) -> int:
    report = fidelity(args)
    for actuators, table in report["open_loop"].items():
        for key, m in table.items():
            div = "never" if m["divergence_time_s"] is None else f"{m['divergence_time_s']:.2f} s"
            print(f"{actuators:6s} {key:22s} hitch rms {m['hitch_rms_deg']:6.2f} deg  position rmse "
                  f"{m['position_rmse_in']:6.2f} in  max {m['max_position_error_in']:6.2f} in  "
                  f"out of tolerance: {div} (of {m['duration_s']:.2f} s)")
    if "closed_loop" in report:
        c = report["closed_loop"]
        print(f"closed loop, {c['trials']} trials: kinematic success {c['kinematic']['success_rate']:.2f} "
              f"(mean length {c['kinematic']['mean_length']:.0f}), mujoco success {c['mujoco']['success_rate']:.2f} "
              f"(mean length {c['mujoco']['mean_length']:.0f}), outcomes agree in {c['outcome_agreement']:.2f}")
    print(f"report written to {Path(args.out) / 'fidelity.json'}")
    return 0
