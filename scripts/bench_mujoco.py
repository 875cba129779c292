"""Speed of the MuJoCo rig: physics steps/s, real-time factor, control steps/s.

Usage: python scripts/bench_mujoco.py [--trials N] [--seconds S]

* physics: raw ``mujoco.mj_step`` on the rig's model while it backs with
  bang-bang steering (what one control period costs inside MuJoCo);
* rig: ``MujocoRig.step`` control periods per second (servo, sensors, noise,
  judging), and the real-time factor (simulated s per wall s);
* train: ``icarl train --rig mujoco`` for ``--trials`` trials (indexed size 8,
  case 1), wall time and control steps/s including the learner.

Single-threaded; prints figures, asserts nothing.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from icarl.robot import InitialConditions
from icarl.task import Task
from icarl.train import TrainArgs, train
from sim.mujoco_config import MujocoConfig
from sim.mujoco_rig import MujocoRig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=500, help="trials of the icarl train run (0: skip)")
    parser.add_argument("--seconds", type=float, default=3.0, help="wall seconds per micro-benchmark")
    args = parser.parse_args()
    task = Task.for_case(1)
    rig = MujocoRig(task, MujocoConfig())
    period = task.config.control_period
    angle = task.steering_angle

    # Physics alone: the rig's own model and data, stepped in C.
    m, d = rig.physics.model.ptr, rig.physics.data.ptr
    rig.reset(InitialConditions(0.0, 0.0))
    steps, started = 0, time.perf_counter()
    while time.perf_counter() - started < args.seconds:
        for k in range(200):
            d.ctrl[0] = 0.0
            mujoco.mj_step(m, d, nstep=rig.substeps)
            steps += rig.substeps
        rig.reset(InitialConditions(0.0, 0.0))
    physics_rate = steps / (time.perf_counter() - started)
    print(f"physics: {physics_rate:,.0f} mj_step/s (timestep {m.opt.timestep} s) = "
          f"{physics_rate * m.opt.timestep:,.0f}x real time")

    # The rig: control periods with bang-bang steering, re-placed at each trial end.
    rng = np.random.default_rng(0)
    controls, started = 0, time.perf_counter()
    obs = rig.reset(task.sample_initial(rng))
    while time.perf_counter() - started < args.seconds:
        steer = angle if (math.copysign(1, obs.goal_angle) + 2 * obs.hitch_angle) >= 0 else -angle
        obs = rig.step(steer)
        controls += 1
        if obs.outcome.ended:
            obs = rig.reset(task.sample_initial(rng))
    control_rate = controls / (time.perf_counter() - started)
    print(f"rig: {control_rate:,.0f} control steps/s = {control_rate * rig.substeps:,.0f} physics steps/s = "
          f"{control_rate * period:,.0f}x real time")

    if args.trials > 0:
        with tempfile.TemporaryDirectory() as out:
            started = time.perf_counter()
            summary = train(TrainArgs(rig="mujoco", trials=args.trials, out=Path(out), progress=False))
            wall = time.perf_counter() - started
        total = sum(summary["lengths"])
        print(f"train: icarl train --rig mujoco --trials {args.trials}: {wall:.1f} s wall, "
              f"{total:,} control steps ({total / wall:,.0f}/s), ultimate success rate "
              f"{summary['ultimate_success_rate']:.3f}")


if __name__ == "__main__":
    main()
