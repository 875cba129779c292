"""Build a rig from its command-line name: ``kinematic``, ``mujoco``, or
``serial:PORT[?options]`` for a robot on a serial line (``hardware.serial_rig``)."""

from __future__ import annotations

from icarl.config import Config
from icarl.errors import UserError
from icarl.outline import BodyGeometry
from icarl.robot import Rig
from icarl.task import Task

RIG_NAMES = ("kinematic", "mujoco", "serial:PORT")
RIG_HELP = ("kinematic, mujoco, or serial:PORT[?OPTIONS] for a robot on a serial line (e.g. "
            "serial:/dev/ttyUSB0?timeout=0.5&retries=3; OPTIONS: docs/hardware.md)")
"""The rigs, for the help of a ``--rig`` flag."""


def _unknown(name: str) -> UserError:
    return UserError(f"unknown rig {name!r}: choose one of {', '.join(RIG_NAMES)}")


def check_rig(name: str) -> None:
    """Reject a rig name (or serial options) that :func:`make_rig` would
    refuse, before a command creates anything."""
    if name in ("kinematic", "mujoco"):
        return
    if not name.startswith("serial:"):
        raise _unknown(name)
    from hardware.serial_rig import parse_rig_name

    parse_rig_name(name)


def rig_identity(name: str) -> str:
    """What of a rig's name makes the experiment, for a run's identity: its
    kind, not the port or the link's settings (a robot may come back on
    another device, slower), but whether a serial robot positions itself,
    which makes the trials' starts its own draws rather than the run's."""
    kind = name.split(":", 1)[0]
    if kind == "serial":
        from hardware.serial_rig import parse_rig_name

        try:
            if parse_rig_name(name)[1].self_position:
                return SELF_POSITIONED
        except UserError:  # a name this command did not give (a damaged file's): as it reads
            return name
    return kind


SELF_POSITIONED = "serial, self-positioned"
""":func:`rig_identity` of a serial robot that positions itself."""


def rig_difference(theirs: object, mine: object) -> str:
    """Why two :func:`rig_identity` values differ, where the names alone do
    not say: '' or a clause to add to a refusal. ``theirs`` is read from a
    file, and may be anything."""
    if isinstance(theirs, str) and isinstance(mine, str) and {theirs, mine} == {"serial", SELF_POSITIONED}:
        return ("; one robot positions itself (self_position=1) and the other does not: a run recorded "
                "before icarl told them apart reads as not")
    return ""


def make_rig(name: str, task: Task, config: Config, seed: int | None = None) -> Rig:
    """The rig called ``name`` running ``task``; ``seed``, a run's, seeds the
    MuJoCo rig's sensor noise together with ``mujoco.noise.seed``."""
    if name == "kinematic":
        from sim.kinematic import KinematicRig

        return KinematicRig(task, config.kinematic)
    if name == "mujoco":
        from sim.mujoco_rig import MujocoRig

        return MujocoRig(task, config.mujoco, seed)
    if not name.startswith("serial:"):
        raise _unknown(name)
    from hardware.serial_rig import SerialRig, parse_rig_name

    port, options = parse_rig_name(name)
    return SerialRig(task, port, options)


def drawn_geometry(name: str, rig: Rig, config: Config) -> BodyGeometry:
    """How to draw ``rig``, made by :func:`make_rig` from ``name``: the MuJoCo
    rig's wheelbase is its model's (a model of its own may differ from
    ``[kinematic]``); every other rig draws the kinematic one's."""
    return BodyGeometry(wheelbase=rig.physics.wheelbase() if name == "mujoco" else config.kinematic.wheelbase)
