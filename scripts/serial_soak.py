"""Fault soak of the serial path: SerialRig against the pty emulator.

Part 1 (frames): trains a learner for ``--trials`` trials through a faulty
line and checks every reply the host accepted against the clean frame the
emulator made for that SEQ. Part 2 (disconnects): runs ``icarl train`` over
the same faulty line with the line pulled every ``--pull-every`` requests,
rerunning the same command until the run is complete, and checks that no
finished trial was lost or changed.

    python scripts/serial_soak.py --trials 20 --seed 0

Prints: frames on the line, % corrupted or dropped, corrupt frames accepted
(must be 0), stale/duplicate frames rejected, trials aborted, trials lost
(finished trials that a later checkpoint or the finished run no longer
holds; must be 0), checkpoints whose trials the finished run changed (must
be 0). Exit status 1 if a must-be-zero count is not zero.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from hardware.emulator import Emulator, EmulatorThread, Faults, build
from hardware.serial_rig import SerialOptions, SerialRig
from icarl import checkpoint
from icarl.config import Config
from icarl.errors import UserError
from icarl.robot import Outcome
from icarl.run import setup
from icarl.train import TrainArgs, run_identity, train
from icarl.trial import run_trial


def line_faults(ns: argparse.Namespace, seed: int, **extra) -> Faults:
    return Faults(drop=ns.drop, corrupt=ns.corrupt, duplicate=ns.duplicate, garbage=ns.garbage,
                  oversize=ns.oversize, latency=ns.latency, latency_prob=ns.latency_prob,
                  faults_after=1, seed=seed, **extra)


def frames_part(ns: argparse.Namespace) -> dict:
    config = Config.defaults(ns.system)
    task, learner, rng = setup(ns.system, ns.size, ns.case, config, ns.seed)
    robot, robot_task = build("kinematic", ns.case, None, ns.system)
    emulator = Emulator(robot, robot_task, line_faults(ns, ns.seed), record=True)
    accepted_corrupt = checked = 0
    outcomes = []
    with EmulatorThread(emulator):
        rig = SerialRig(task, emulator.device, SerialOptions(timeout=ns.timeout, reset_timeout=ns.timeout,
                                                             retries=ns.retries, abort_limit=10**9))

        def check(_obs) -> None:
            nonlocal accepted_corrupt, checked
            frame = rig.last_frame
            if frame is None or _obs.outcome is Outcome.ABORTED:
                return
            checked += 1
            clean = emulator.sent[frame.seq]
            if clean[6:-2] != frame.payload or clean[5] != frame.type:
                accepted_corrupt += 1

        with rig:
            for _ in range(ns.trials):
                outcomes.append(run_trial(rig, learner, task, task.sample_initial(rng), on_step=check).outcome)
        host = rig.stats.as_dict()
    emu = emulator.stats
    to_robot = host["requests"] + host["retransmissions"]
    to_host = emu.replies + emu.replies_duplicated
    faulty = emu.requests_dropped + emu.replies_dropped + emu.replies_corrupted
    return {
        "frames_to_robot": to_robot, "frames_to_host": to_host, "frames": to_robot + to_host,
        "pct_corrupted_or_dropped": round(100.0 * faulty / (to_robot + to_host), 2),
        "corrupted": emu.replies_corrupted, "dropped": emu.requests_dropped + emu.replies_dropped,
        "duplicated": emu.replies_duplicated, "oversize": emu.oversize_frames, "garbage_bursts": emu.garbage_bursts,
        "delayed": emu.replies_delayed,
        "host_crc_rejects": host["crc_errors"], "host_too_long_rejects": host["too_long"],
        "stale_or_duplicate_rejected": host["stale_or_duplicate"], "retransmissions": host["retransmissions"],
        "replies_checked": checked, "corrupt_frames_accepted": accepted_corrupt,
        "trials": len(outcomes), "trials_aborted": sum(o is Outcome.ABORTED for o in outcomes),
        "successes": sum(o is Outcome.SUCCESS for o in outcomes),
    }


def disconnect_part(ns: argparse.Namespace) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        link = Path(tmp) / "robot"
        args = TrainArgs(system=ns.system, size=ns.size, case=ns.case, trials=ns.disconnect_trials, seed=ns.seed,
                         rig=f"serial:{link}?timeout={ns.timeout}&reset_timeout={ns.timeout}&retries={ns.retries}",
                         out=Path(tmp) / "run", progress=False)
        config = Config.load(None, ns.system)
        saved: list[list[str]] = []
        pulls = 0
        for attempt in range(1000):
            robot, robot_task = build("kinematic", ns.case, None, ns.system)
            emulator = Emulator(robot, robot_task, line_faults(ns, ns.seed + 1 + attempt,
                                                               disconnect_after=ns.pull_every))
            with EmulatorThread(emulator):
                emulator.link(link)
                try:
                    summary = train(args)
                    break
                except UserError as err:
                    if "rerun the same command" not in str(err):
                        raise
                    pulls += 1
                    _, progress = checkpoint.load(args.out, run_identity(args, config))
                    saved.append([o.name.lower() for o in progress.outcomes])
        final = summary["outcomes"]
        changed = sum(any(a != b for a, b in zip(s, final)) for s in saved)
        # Finished trials a later checkpoint (or the finished run) no longer
        # holds: each resume starts from the checkpoint before it, so they
        # must only grow.
        later = saved[1:] + [final]
        lost = (args.trials - len(final)) + sum(max(0, len(a) - len(b)) for a, b in zip(saved, later))
    return {"disconnect_trials": args.trials, "line_pulls": pulls, "resumes": summary.get("resumes", 0),
            "trials_aborted_in_run": final.count("aborted"), "trials_lost": lost,
            "checkpoints_changed_later": changed}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--system", default="indexed")
    p.add_argument("--size", type=int, default=8)
    p.add_argument("--case", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--disconnect-trials", type=int, default=12)
    p.add_argument("--pull-every", type=int, default=700, help="requests between pulled lines")
    p.add_argument("--timeout", type=float, default=0.05)
    p.add_argument("--retries", type=int, default=3)
    p.add_argument("--drop", type=float, default=0.05)
    p.add_argument("--corrupt", type=float, default=0.05)
    p.add_argument("--duplicate", type=float, default=0.05)
    p.add_argument("--garbage", type=float, default=0.02)
    p.add_argument("--oversize", type=float, default=0.01)
    p.add_argument("--latency", type=float, default=0.1)
    p.add_argument("--latency-prob", type=float, default=0.002)
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    ns = p.parse_args()
    started = time.perf_counter()
    figures = frames_part(ns) | disconnect_part(ns)
    figures["wall_s"] = round(time.perf_counter() - started, 1)
    if ns.json:
        print(json.dumps(figures, indent=2))
    else:
        for key, value in figures.items():
            print(f"{key:32s} {value}")
    ok = figures["corrupt_frames_accepted"] == 0 and figures["trials_lost"] == 0 \
        and figures["checkpoints_changed_later"] == 0
    print("PASS" if ok else "FAIL: corrupt frames accepted or trials lost", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
