"""Speed of the MuJoCo rig: physics steps/s, real-time factor, control steps/s.

Usage: python scripts/bench_mujoco.py [--trials N] [--seconds S]

* physics: raw ``mujoco.mj_step`` on the rig's model while it backs with
  bang-bang steering, restarted when the hitch passes the task's limit (what
  one control period of a trial costs inside MuJoCo);
* rig: ``MujocoRig.step`` control periods per second (servo, sensors, noise,
  judging), and the real-time factor (simulated s per wall s);
* train: ``icarl train --rig mujoco`` for ``--trials`` trials (indexed size 8,
  case 1), wall time and control steps/s including the learner.

Single-threaded. Each figure is given per wall second and per CPU second of
this process (``time.process_time``), which is the figure to trust on a
shared machine. Prints figures, asserts nothing.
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

    # Physics alone: the rig's own model and data, stepped in C. The servo
    # setpoint swings between the steering limits, as in bang-bang trials, and
    # a "trial" ends where a real one would fail, at the task's hitch limit:
    # past it the hitch runs into its 120 deg stop, whose limit constraint is
    # extra solver work that no trial ever pays.
    m, d = rig.physics.model.ptr, rig.physics.data.ptr
    hitch = int(m.jnt_qposadr[m.joint("hitch").id])
    rig.reset(InitialConditions(0.0, 0.0))
    steps, started, cpu = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - started < args.seconds:
        for k in range(200):
            d.ctrl[0] = rig.physics.slew_rate if (k // 10) % 2 else -rig.physics.slew_rate
            mujoco.mj_step(m, d, nstep=rig.substeps)
            steps += rig.substeps
            if abs(d.qpos[hitch]) > task.hitch_limit:
                break
        rig.reset(InitialConditions(0.0, 0.0))
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    print(f"physics: {steps / wall:,.0f} mj_step/s wall, {steps / cpu:,.0f} per CPU s (timestep "
          f"{m.opt.timestep} s) = {steps / wall * m.opt.timestep:,.0f}x / {steps / cpu * m.opt.timestep:,.0f}x real time")

    # The rig: control periods with bang-bang steering, re-placed at each trial end.
    rng = np.random.default_rng(0)
    controls, started, cpu = 0, time.perf_counter(), time.process_time()
    obs = rig.reset(task.sample_initial(rng))
    while time.perf_counter() - started < args.seconds:
        steer = angle if (math.copysign(1, obs.goal_angle) + 2 * obs.hitch_angle) >= 0 else -angle
        obs = rig.step(steer)
        controls += 1
        if obs.outcome.ended:
            obs = rig.reset(task.sample_initial(rng))
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    print(f"rig: {controls / wall:,.0f} control steps/s wall, {controls / cpu:,.0f} per CPU s = "
          f"{controls / wall * period:,.0f}x / {controls / cpu * period:,.0f}x real time "
          f"({rig.substeps} physics steps each)")

    if args.trials > 0:
        with tempfile.TemporaryDirectory() as out:
            started, cpu = time.perf_counter(), time.process_time()
            summary = train(TrainArgs(rig="mujoco", trials=args.trials, out=Path(out), progress=False))
            wall, cpu = time.perf_counter() - started, time.process_time() - cpu
        total = sum(summary["lengths"])
        print(f"train: icarl train --rig mujoco --trials {args.trials}: {wall:.1f} s wall, {cpu:.1f} CPU s, "
              f"{total:,} control steps ({total / cpu:,.0f} per CPU s), ultimate success rate "
              f"{summary['ultimate_success_rate']:.3f}")


if __name__ == "__main__":
    main()
