"""Build a rig from its command-line name: ``kinematic`` (more in time)."""

from __future__ import annotations

from icarl.config import Config
from icarl.errors import UserError
from icarl.robot import Rig
from icarl.task import Task

RIG_NAMES = ("kinematic",)


def make_rig(name: str, task: Task, config: Config) -> Rig:
    """The rig called ``name`` running ``task``."""
    if name == "kinematic":
        from sim.kinematic import KinematicRig

        return KinematicRig(task, config.kinematic)
    raise UserError(f"unknown rig {name!r}: choose one of {', '.join(RIG_NAMES)}")
