"""The MuJoCo truck and trailer: loading the model and named physics accessors.

:class:`TruckPhysics` is a ``dm_control.mujoco.Physics`` for
``models/truck_trailer.xml`` (shipped as package data of ``sim.models``).
Both the robot-interface rig (``sim.mujoco_rig``) and the dm_control
environment (``sim.truck_env``) drive the model through it, so the servo,
the placement and the readings have one implementation.

**Units.** The model is SI (metres); every accessor here speaks the robot
interface's units: inches and radians.

**Readings.** ``hitch_angle`` is the hitch ``jointpos`` sensor. The goal
angle, the trailer pose and the goal distance come from the frame sensors of
the ``trailer_reference`` site (trailer axle midpoint), the ``hitch`` site
and the ``goal`` site, through :class:`icarl.robot.Pose`.

**Actuators.** Each physics step, the steering servo's setpoint moves toward
the steering target at the slew rate (exactly: the setpoint is an integrator
whose rate the controller sets so the target is reached on a step boundary,
then holds); the drive servo holds the mean rear-wheel speed that gives the
commanded ground speed.
"""

from __future__ import annotations

from sim.headless import require_mujoco

require_mujoco()  # before mujoco and dm_control: MUJOCO_GL=egl unless set

import contextlib
import ctypes
import hashlib
import math
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
from absl import logging
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control

from icarl.config import ConfigError
from icarl.errors import UserError
from icarl.robot import InitialConditions, Pose
from sim import kinematics, models
from sim.mujoco_config import MujocoConfig, problems

_UNSTABLE = "Nan, Inf or huge value in Q"
"""How MuJoCo's warnings of an unstable simulation (mjWARN_BADQPOS, BADQVEL,
BADQACC) begin."""


_checked = {"depth": 0, "said": ""}
"""Inside ``TruckPhysics.check_invalid_state`` (``depth``), and MuJoCo's
last warning there (``said``)."""


@ctypes.CFUNCTYPE(None, ctypes.c_char_p)
def _warning(message: bytes) -> None:
    """MuJoCo's warning callback, in place of dm_control's, which logs every
    warning. One raised inside the rig's check (every stepping of it) is
    not logged but kept for the ``PhysicsError`` that the check raises and
    the rig reports: logged, it added lines to a one-line error. Nor is an
    unstable simulation's, for the same reason."""
    text = message.decode(errors="replace")
    if _checked["depth"]:
        _checked["said"] = text.strip()
    elif not text.startswith(_UNSTABLE):
        logging.warning(text)


mujoco.set_mju_user_warning(_warning)  # module-level, like dm_control's: C keeps only a pointer

METRE_PER_INCH = 0.0254
MODEL_FILE = "truck_trailer.xml"

REQUIRED = {
    "body": ("truck", "trailer", "goal", "steering_link"),
    "joint": ("truck_root", "hitch", "steering", "rear_left_wheel", "rear_right_wheel"),
    "actuator": ("steering", "drive"),
    "sensor": ("hitch_angle", "steering_angle", "hitch_pos", "truck_xaxis", "trailer_pos",
               "trailer_xaxis", "goal_pos"),
    "site": ("hitch", "trailer_reference", "goal"),
    "geom": ("rear_left_wheel",),
}
"""Names the rig needs in a model, by MuJoCo object type."""

SENSOR_WIRING = {
    "hitch_angle": ("jointpos", "joint", "hitch"),
    "steering_angle": ("jointpos", "joint", "steering"),
    "hitch_pos": ("framepos", "site", "hitch"),
    "truck_xaxis": ("framexaxis", "site", "hitch"),
    "trailer_pos": ("framepos", "site", "trailer_reference"),
    "trailer_xaxis": ("framexaxis", "site", "trailer_reference"),
    "goal_pos": ("framepos", "site", "goal"),
}
"""What the rig reads each required sensor as: (type, object type, object),
in the world frame."""

MAX_SINK = 0.05
"""The most a wheel may sink into the floor as the rig settles, a fraction
of its radius (settling the default 0.1 s, the packaged model sinks 0.25 %
at the default timestep, 1 % at 0.01 s and 11 % at 0.025 s)."""

PROBE_SETTLE_TIME = 0.1
"""How long the rig settles for :meth:`TruckPhysics.settle_problems` when
``mujoco.settle_time`` is 0 (its default is 0.1 s too)."""

WHEELS = ("rear_left_wheel", "rear_right_wheel", "front_left_wheel", "front_right_wheel",
          "trailer_left_wheel", "trailer_right_wheel")
"""Wheel spin joints (and bodies), set rolling at the start of a trial."""


class ModelError(UserError):
    """A model file that cannot be used; the message names the file and the problem."""


def packaged_model() -> Path:
    """The model shipped in the ``sim.models`` package."""
    return models.path(MODEL_FILE)


def model_digest(path: str | Path = "") -> str | None:
    """SHA-256 of the MJCF file at ``path`` (default: the packaged one), so
    that a run made with one model is not resumed or reused with an edited
    one; ``None`` if the file cannot be read (loading it reports why). Files
    the MJCF includes are not hashed: the packaged model includes none."""
    try:
        return hashlib.sha256(Path(path or packaged_model()).read_bytes()).hexdigest()
    except OSError:
        return None


def missing_names(model: mujoco.MjModel) -> list[str]:
    """The required names (``kind 'name'``) that ``model`` lacks."""
    out = []
    for kind, names in REQUIRED.items():
        obj = getattr(mujoco.mjtObj, f"mjOBJ_{kind.upper()}")
        out.extend(f"{kind} '{name}'" for name in names if mujoco.mj_name2id(model, obj, name) < 0)
    return out


def miswired_sensor(model: mujoco.MjModel) -> str | None:
    """The first required sensor that is not what the rig reads it as
    (:data:`SENSOR_WIRING`), said so, or ``None``: a framequat read as a
    position, or a sensor of another object, would give wrong readings, not
    an error."""
    for name, (kind, objtype, objname) in SENSOR_WIRING.items():
        i = model.sensor(name).id
        has_kind = mujoco.mjtSensor(model.sensor_type[i]).name.removeprefix("mjSENS_").lower()
        has_type = mujoco.mjtObj(model.sensor_objtype[i]).name.removeprefix("mjOBJ_").lower()
        has_name = mujoco.mj_id2name(model, model.sensor_objtype[i], model.sensor_objid[i])
        if (has_kind, has_type, has_name) != (kind, objtype, objname):
            return (f"sensor '{name}' is a {has_kind} of {has_type} '{has_name}', where the rig reads a {kind} "
                    f"of {objtype} '{objname}'")
        if model.sensor_refid[i] >= 0:
            return f"sensor '{name}' is measured in the frame of another object, where the rig reads world frames"
    return None


def model_file_problem(path: str | Path) -> str | None:
    """Why there is no model file to read at ``path`` (missing, a
    directory, a name too long), said so; ``None`` if there is one."""
    path = Path(path)
    try:
        if path.is_file():
            return None
        if path.exists():
            return f"MuJoCo model {path} is {'a directory' if path.is_dir() else 'no regular file'}, not a model file"
    except OSError as err:  # a name too long
        return f"cannot read MuJoCo model {path}: {err.strerror or err}"
    return f"MuJoCo model not found: {missing_model(path)}"


def missing_model(path: str | Path) -> str:
    """``path`` as a message names a model file not found: a relative path
    with the place looked in (the current directory, not the config file's)."""
    path = Path(path)
    return str(path) if path.is_absolute() else f"{path} (looked for {Path.cwd() / path})"


_KINEMATIC_SENSORS = {mujoco.mjtSensor.mjSENS_JOINTPOS, mujoco.mjtSensor.mjSENS_BALLQUAT}
_FRAME_SENSORS = {mujoco.mjtSensor.mjSENS_FRAMEPOS, mujoco.mjtSensor.mjSENS_FRAMEQUAT,
                  mujoco.mjtSensor.mjSENS_FRAMEXAXIS, mujoco.mjtSensor.mjSENS_FRAMEYAXIS,
                  mujoco.mjtSensor.mjSENS_FRAMEZAXIS}
_KINEMATIC_FRAMES = {mujoco.mjtObj.mjOBJ_UNKNOWN, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_XBODY,
                     mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_SITE}
"""What ``mj_kinematics`` brings up to date (``TruckPhysics.step``): joint
positions, and the frames of bodies, geoms and sites, not those of cameras
(``mj_camlight``), tendons or centres of mass, whose position-stage sensors
would read the state before the last step."""


def stale_sensor(model: mujoco.MjModel) -> str | None:
    """The first sensor (``'name' (type)``) that ``mj_kinematics`` and
    ``mj_sensorPos`` leave stale after a step, or ``None``."""
    for i in range(model.nsensor):
        kind = mujoco.mjtSensor(model.sensor_type[i])
        fresh = kind in _KINEMATIC_SENSORS or (
            kind in _FRAME_SENSORS and mujoco.mjtObj(model.sensor_objtype[i]) in _KINEMATIC_FRAMES
            and mujoco.mjtObj(model.sensor_reftype[i]) in _KINEMATIC_FRAMES)
        if not fresh:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, i) or f"#{i}"
            return f"'{name}' ({kind.name.removeprefix('mjSENS_').lower()})"
    return None


def load_model(path: str | Path = "", timestep: float | None = None) -> mujoco.MjModel:
    """Load and check an MJCF model (default: the packaged one)."""
    path = Path(path) if path else packaged_model()
    problem = model_file_problem(path)
    if problem:
        raise ModelError(problem)
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:
        detail = "; ".join(line.strip() for line in str(err).splitlines() if line.strip()) or "unknown error"
        raise ModelError(f"cannot load MuJoCo model {path}: {detail}") from None
    missing = missing_names(model)
    if missing:
        raise ModelError(f"MuJoCo model {path} lacks {', '.join(missing)}")
    miswired = miswired_sensor(model)
    if miswired:
        raise ModelError(f"MuJoCo model {path}: {miswired}")
    stale = stale_sensor(model)
    if stale:
        raise ModelError(f"MuJoCo model {path}: sensor {stale} would read one physics step late (the rig "
                         "refreshes sensors by kinematics alone): use jointpos, or frame sensors of sites, "
                         "bodies or geoms")
    if model.body_mocapid[model.body("goal").id] < 0:
        raise ModelError(f"MuJoCo model {path}: body 'goal' must be a mocap body (mocap=\"true\"), "
                         "which the rig moves to each trial's goal")
    if model.jnt_type[model.joint("truck_root").id] != mujoco.mjtJoint.mjJNT_FREE:
        raise ModelError(f"MuJoCo model {path}: joint 'truck_root' must be a free joint")
    steering = model.actuator("steering").id
    if model.actuator_dyntype[steering] != mujoco.mjtDyn.mjDYN_INTEGRATOR or model.actuator_actadr[steering] < 0:
        # The servo's setpoint is the actuator's activation, ramped at the slew rate.
        raise ModelError(f"MuJoCo model {path}: actuator 'steering' must be an integrator "
                         "(an <intvelocity> servo, whose activation is the steering setpoint)")
    if timestep is not None:
        if not timestep > 0:
            raise ModelError(f"timestep must be positive, got {timestep}")
        model.opt.timestep = timestep
    return model


def _yaw(xaxis: np.ndarray) -> float:
    return math.atan2(xaxis[1], xaxis[0])


class TruckPhysics(dm_mujoco.Physics):
    """Physics of the truck-and-trailer model with named accessors."""

    @contextlib.contextmanager
    def check_invalid_state(self) -> Iterator[None]:
        """dm_control's check, its ``PhysicsError`` carrying MuJoCo's own
        words for the last warning, which is then not logged (:func:`_warning`)."""
        _checked["depth"] += 1
        if _checked["depth"] == 1:
            _checked["said"] = ""
        try:
            with super().check_invalid_state():
                yield
        except control.PhysicsError as err:
            if not _checked["said"] or _checked["depth"] > 1:  # the outermost check says it, once
                raise
            raise control.PhysicsError(f"{err} ({_checked['said']})") from None
        finally:
            _checked["depth"] -= 1

    def after_reset(self) -> None:
        """dm_control's, whose ``PhysicsError`` the construction of a
        physics logs as a warning: passed over here, since the rig's first
        checked stepping (``place``) meets the same state and reports it."""
        try:
            super().after_reset()
        except control.PhysicsError:
            pass

    slew_rate = math.radians(400.0)
    """Steering servo slew rate, rad/s; ``inf``: instant setpoint."""

    @classmethod
    def load(cls, path: str | Path = "", timestep: float | None = None,
             slew_rate_deg_s: float = 400.0) -> "TruckPhysics":
        if not slew_rate_deg_s > 0:
            raise ModelError(f"slew rate must be positive, got {slew_rate_deg_s}")
        physics = cls.from_model(wrapper.MjModel(load_model(path, timestep)))
        physics.slew_rate = math.radians(slew_rate_deg_s)
        if math.isfinite(physics.slew_rate):
            # The model's steering command range is the slew rate, so a model
            # saved or opened in the viewer moves like the rig does.
            physics.model.actuator_ctrlrange[physics._steer_act] = (-physics.slew_rate, physics.slew_rate)
        return physics

    @classmethod
    def for_task(cls, config: MujocoConfig, speed: float, steering_angle: float, start_distance: float,
                 control_period: float) -> "TruckPhysics":
        """:meth:`load` for a rig configured by ``config`` that runs a task at
        ``speed`` (in/s) and ``steering_angle`` (radians), one control step
        every ``control_period`` (s): ``ConfigError`` for a config
        :func:`sim.mujoco_config.problems` refuses, a period that is not a
        whole number of physics timesteps, or a task the model cannot follow
        (:meth:`task_problems`, judged once the wheels have settled, at the
        radius the drive is commanded with)."""
        errors = problems(config)
        if errors:
            raise ConfigError(errors[0])
        # Before the model is settled: at a timestep the period does not
        # divide (1 s, say) the settled drive would be reported wrong instead.
        try:  # dm_control's test, so that the rig takes what the environment (``backing``) takes
            control.compute_n_steps(control_period, config.timestep)
        except ValueError:
            raise ConfigError(f"the control period ({control_period} s) must be a whole number of mujoco.timestep "
                              f"({config.timestep} s)") from None
        physics = cls.load(config.model, config.timestep, config.slew_rate_deg_s)
        # With no settle at reset the rig is still tried on its wheels, for
        # the check; then it drives on the geometric radius, as configured.
        settle = config.settle_time or PROBE_SETTLE_TIME
        try:
            physics.place(InitialConditions(0.0, 0.0), start_distance, settle)
        except control.PhysicsError as err:
            physics.free()
            raise ConfigError(f"the model diverges as it settles on its wheels at mujoco.timestep "
                              f"{config.timestep} s ({err})") from None
        errors = physics.settle_problems(settle)
        if not config.settle_time:
            physics._rolling_radius_m = physics._wheel_radius_m
        errors += physics.task_problems(speed, steering_angle)
        if errors:
            physics.free()
            raise ConfigError(errors[0])
        return physics

    _OWN = ("slew_rate", "_rolling_radius_m", "_target")
    """What this class keeps outside MuJoCo's data, which dm_control's
    ``copy`` and pickling carry alone."""

    def copy(self, share_model: bool = False) -> "TruckPhysics":
        new = super().copy(share_model)
        new.__dict__.update(self._own())
        return new

    def __getstate__(self) -> tuple:
        return self.data, self._own()

    def __setstate__(self, state: tuple) -> None:
        data, own = state
        super().__setstate__(data)
        self.__dict__.update(own)

    def _own(self) -> dict:
        return {name: self.__dict__[name] for name in self._OWN if name in self.__dict__}

    def _reload_from_data(self, data) -> None:  # dm_control hook: (re)bind ids
        super()._reload_from_data(data)
        m = self.model.ptr
        self._steer_act = m.actuator("steering").id
        self._drive_act = m.actuator("drive").id
        self._steer_actadr = int(m.actuator_actadr[self._steer_act])
        self._sensor = {name: int(m.sensor_adr[m.sensor(name).id]) for name in REQUIRED["sensor"]}
        self._root_qpos = int(m.jnt_qposadr[m.joint("truck_root").id])
        self._root_qvel = int(m.jnt_dofadr[m.joint("truck_root").id])
        self._hitch_qpos = int(m.jnt_qposadr[m.joint("hitch").id])
        self._goal_mocap = int(m.body_mocapid[m.body("goal").id])
        self._wheel_radius_m = float(m.geom_size[m.geom("rear_left_wheel").id][0])
        self._rolling_radius_m = self._wheel_radius_m
        self._steer_limit = float(m.actuator_actrange[self._steer_act][1]) if m.actuator_actlimited[self._steer_act] \
            else math.radians(45.0)
        self._steer_qpos = int(m.jnt_qposadr[m.joint("steering").id])
        self._steer_qvel = int(m.jnt_dofadr[m.joint("steering").id])
        self._hitch_qvel = int(m.jnt_dofadr[m.joint("hitch").id])
        # Ackermann equalities (joint1 = polynomial of the steering joint):
        # (qpos address, dof address, coefficients), for ideal steering.
        steer_id = m.joint("steering").id
        self._linkage = [
            (int(m.jnt_qposadr[m.eq_obj1id[i]]), int(m.jnt_dofadr[m.eq_obj1id[i]]), m.eq_data[i][:5].copy())
            for i in range(m.neq)
            if m.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT and m.eq_obj2id[i] == steer_id
        ]
        # (dof address, lateral offset m, on the trailer?) of each wheel spin joint.
        self._wheels = [(int(m.jnt_dofadr[m.joint(name).id]), float(m.body(name).pos[1]), name.startswith("trailer"))
                        for name in WHEELS if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0]
        self._target = 0.0

    # ------------------------------------------------------------- geometry
    def trailer_length(self) -> float:
        """Hitch to trailer reference point, inches (from the model at qpos0)."""
        m = self.model.ptr
        return float(np.linalg.norm(m.site_pos[m.site("trailer_reference").id])) / METRE_PER_INCH

    def wheelbase(self) -> float:
        """Rear axle to front axle, inches (the steering link's position)."""
        return float(self.model.ptr.body("steering_link").pos[0]) / METRE_PER_INCH

    def wheel_radius(self) -> float:
        """Rear wheel radius, inches."""
        return self._wheel_radius_m / METRE_PER_INCH

    @property
    def steering_limit(self) -> float:
        """The servo's setpoint limit, radians (the spec's 45 deg)."""
        return self._steer_limit

    def max_speed(self) -> float:
        """The fastest ground speed the drive can command, in/s: its control
        range over :meth:`drive_command`'s ratio (``inf`` if unlimited)."""
        m = self.model.ptr
        if not m.actuator_ctrllimited[self._drive_act]:
            return math.inf
        return float(np.abs(m.actuator_ctrlrange[self._drive_act]).min()) / self.drive_command(1.0)

    def settle_problems(self, settle_time: float) -> list[str]:
        """What is wrong with how the rig rested on its wheels at the last
        :meth:`place`, which settled for ``settle_time`` s: wheels that sank
        more than :data:`MAX_SINK` of their radius into the floor (a timestep
        too long for the contacts, contacts too soft, or a settle too short
        for the wheels to stop bouncing) would have the drive run on a
        radius far from the wheel's, and the rig far from the kinematic
        model."""
        sink = 1.0 - self._rolling_radius_m / self._wheel_radius_m
        settled = self.settle_steps(settle_time) * self.timestep()  # what place() ran, not what was asked
        if sink > MAX_SINK:
            return [f"the wheels sink {100 * sink:.1f} % of their radius into the floor after settling for "
                    f"{settled:g} s (at most {100 * MAX_SINK:g} %): a shorter mujoco.timestep than "
                    f"{self.timestep():g} s, a longer mujoco.settle_time, or stiffer contacts in the model"]
        if sink < -MAX_SINK:
            # A timestep or a settle does not lift a model off its wheels:
            # its parts push it up (an actuator too strong, say), or it bounces.
            return [f"the axles stand {100 * -sink:.1f} % of the wheel radius too high after settling for "
                    f"{settled:g} s (at most {100 * MAX_SINK:g} % off the radius): the model does not rest on its "
                    "wheels; check its actuators' gains and force ranges, or give a longer mujoco.settle_time"]
        return []

    def settle_steps(self, settle_time: float) -> int:
        """Physics steps of a settle of ``settle_time`` s (> 0) in :meth:`place`: at least one."""
        return max(1, round(settle_time / self.timestep()))

    def task_problems(self, speed: float, steering_angle: float) -> list[str]:
        """What of a task's speed (in/s) and steering angle (radians) this
        model cannot do: its servos would cap them without a word, and the
        rig would no longer be the task's. The speed is judged at the
        rolling radius of the last :meth:`place` (the wheel radius before)."""
        out = []
        if abs(speed) > self.max_speed() * (1 + 1e-12):
            out.append(f"task.speed {speed:g} in/s is beyond the model's drive, which reaches "
                       f"{self.max_speed():.2f} in/s")
        if abs(steering_angle) > self._steer_limit + 1e-9:
            out.append(f"task.steering_angle_deg {math.degrees(steering_angle):g} is beyond the model's "
                       f"steering limit of {math.degrees(self._steer_limit):.2f} deg")
        return out

    # ------------------------------------------------------------- readings
    def _s(self, name: str, size: int = 1) -> np.ndarray:
        adr = self._sensor[name]
        return self.data.sensordata[adr:adr + size]

    def hitch_angle(self) -> float:
        """Hitch jointpos sensor: truck heading minus trailer heading, radians."""
        return float(self._s("hitch_angle")[0])

    def steering_angle(self) -> float:
        """The steering link's angle (bicycle-equivalent phi), radians."""
        return float(self._s("steering_angle")[0])

    def pose(self) -> Pose:
        """Ground truth from the frame sensors, inches and radians."""
        hx, hy = self._s("hitch_pos", 2) / METRE_PER_INCH
        rx, ry = self._s("trailer_pos", 2) / METRE_PER_INCH
        gx, gy = self._s("goal_pos", 2) / METRE_PER_INCH
        return Pose(float(hx), float(hy), _yaw(self._s("truck_xaxis", 3)), _yaw(self._s("trailer_xaxis", 3)),
                    float(rx), float(ry), float(gx), float(gy))

    def goal_angle(self) -> float:
        return self.pose().goal_angle

    def goal_distance(self) -> float:
        return self.pose().goal_distance

    def lateral_slip(self) -> float:
        """Sideways speed of the rear-axle midpoint in the truck's frame, in/s:
        zero for wheels that roll without slipping (the kinematic model)."""
        d = self.data.ptr
        vx, vy = d.qvel[self._root_qvel], d.qvel[self._root_qvel + 1]
        xaxis = d.xmat[self.model.ptr.jnt_bodyid[self.model.ptr.joint("truck_root").id]].reshape(3, 3)[:, 0]
        heading = math.atan2(xaxis[1], xaxis[0])
        return (-vx * math.sin(heading) + vy * math.cos(heading)) / METRE_PER_INCH

    def finite(self) -> bool:
        return bool(np.isfinite(self.data.qpos).all() and np.isfinite(self.data.qvel).all())

    # ------------------------------------------------------------- commands
    def set_goal(self, x: float, y: float) -> None:
        """Put the goal marker at (x, y) inches on the ground."""
        self.data.mocap_pos[self._goal_mocap] = (x * METRE_PER_INCH, y * METRE_PER_INCH, 0.0)

    def show_goal_radius(self, radius: float) -> None:
        """Draw the goal marker (geom ``goal_marker``, if the model has one: it
        is visual only) as a disc of ``radius`` inches, the task's success
        circle; the packaged model's is 3 in, the default goal radius."""
        marker = mujoco.mj_name2id(self.model.ptr, mujoco.mjtObj.mjOBJ_GEOM, "goal_marker")
        if marker >= 0:
            self.model.ptr.geom_size[marker, 0] = radius * METRE_PER_INCH

    def set_speed(self, speed: float) -> None:
        """Drive at ``speed`` in/s (negative backs) through the differential,
        using the loaded rolling radius (the axle height found at rest, as
        a calibrated odometer would; the soft contacts sink a little)."""
        self.data.ctrl[self._drive_act] = self.drive_command(speed)

    def drive_command(self, speed: float) -> float:
        """The drive's command (mean rear-wheel spin, rad/s) for a ground speed in in/s."""
        return speed * METRE_PER_INCH / self._rolling_radius_m

    def set_steering(self, angle: float) -> None:
        """The steering servo's target, radians, clipped to the steering limit."""
        self._target = min(max(float(angle), -self._steer_limit), self._steer_limit)

    def place(self, initial: InitialConditions, start_distance: float, settle_time: float = 0.0,
              speed: float = 0.0) -> None:
        """Put the rig at the start of a trial as the kinematic rig does
        (``sim.kinematics.place``): trailer reference point at the origin,
        trailer heading 0, the goal ``start_distance`` in away. The rig first
        rests ``settle_time`` s on its wheels so the contacts carry its weight,
        then is put exactly in the drawn pose, rolling at ``speed`` in/s with
        straight steering (the kinematic rig's motion at that instant), and
        the drive is set to hold that speed. Raises
        ``dm_control.rl.control.PhysicsError`` if the settle diverges, or
        MuJoCo warns of the model at the pose."""
        state = np.zeros(kinematics.STATE_SIZE)
        goal = kinematics.place(state, initial.hitch_angle, initial.goal_angle, start_distance,
                                self.trailer_length())
        m, d = self.model.ptr, self.data.ptr
        mujoco.mj_resetData(m, d)
        # Checked as step() is (a divergence would leave MuJoCo's warning count
        # raised, and hide every later one from the check), the pose's
        # computation included, where a singular model warns first; from
        # after the reset, which zeroes the counts the check compares.
        with self.check_invalid_state():
            self.set_goal(*goal)
            self._target = 0.0
            self.set_speed(0.0)
            d.ctrl[self._steer_act] = 0.0
            self._put(state, self._wheel_radius_m)
            if settle_time > 0:
                mujoco.mj_step(m, d, nstep=self.settle_steps(settle_time))
                if not self.finite():
                    raise control.PhysicsError("physics diverged while settling: NaN or infinite state")
                self._rolling_radius_m = float(d.qpos[self._root_qpos + 2])
                self._put(state, self._rolling_radius_m)
            self._roll(state, speed)
            self.set_speed(speed)
            mujoco.mj_forward(m, d)

    def _roll(self, state: np.ndarray, speed: float) -> None:
        """Velocities of the kinematic model at ``state``, steering straight.
        The rates come from ``sim.kinematics.drive`` over a tiny interval,
        so the equations stay in one place."""
        if speed == 0.0:
            return
        eps = 1e-7
        ahead = state.copy()
        kinematics.drive(ahead, 0.0, speed, eps, self.wheelbase(), self.trailer_length(), 1)
        dx, dy, dth0 = (ahead[:3] - state[:3]) / eps
        dth1 = dth0 - (kinematics.hitch(ahead) - kinematics.hitch(state)) / eps
        d = self.data.ptr
        d.qvel[self._root_qvel:self._root_qvel + 3] = (dx * METRE_PER_INCH, dy * METRE_PER_INCH, 0.0)
        d.qvel[self._root_qvel + 5] = dth0  # free-joint angular velocity is in the body frame; z is yaw
        d.qvel[self._hitch_qvel] = dth0 - dth1
        v = speed * METRE_PER_INCH
        trailer_axle = v * math.cos(kinematics.hitch(state))
        for dof, lateral, on_trailer in self._wheels:
            ground = trailer_axle - dth1 * lateral if on_trailer else v
            d.qvel[dof] = ground / self._rolling_radius_m

    def _put(self, state: np.ndarray, height: float) -> None:
        """Planar pose from a kinematic ``state``, the truck origin at
        ``height`` m, every other joint straight, everything at rest."""
        d = self.data.ptr
        d.qpos[:] = self.model.ptr.qpos0
        d.qpos[self._root_qpos:self._root_qpos + 3] = (state[0] * METRE_PER_INCH, state[1] * METRE_PER_INCH, height)
        half = 0.5 * state[2]
        d.qpos[self._root_qpos + 3:self._root_qpos + 7] = (math.cos(half), 0.0, 0.0, math.sin(half))
        d.qpos[self._hitch_qpos] = kinematics.hitch(state)
        d.qvel[:] = 0.0
        d.act[:] = 0.0

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps with the servos running; then bring
        the sensors up to date (after ``mj_step`` they hold pre-step values).
        Only the sensors kinematics brings up to date are refreshed
        (``load_model`` refuses a model with others: :func:`stale_sensor`).
        Raises ``dm_control.rl.control.PhysicsError`` on divergence."""
        m, d = self.model.ptr, self.data.ptr
        with self.check_invalid_state():
            dt = m.opt.timestep
            delta = self._target - d.act[self._steer_actadr]
            if not math.isfinite(self.slew_rate):
                # Ideal steering: setpoint, steering link and knuckles jump
                # to the target (the knuckles by the model's own linkage).
                d.act[self._steer_actadr] = self._target
                d.ctrl[self._steer_act] = 0.0
                d.qpos[self._steer_qpos] = self._target
                d.qvel[self._steer_qvel] = 0.0
                for qadr, dadr, coef in self._linkage:
                    d.qpos[qadr] = sum(c * self._target**k for k, c in enumerate(coef))
                    d.qvel[dadr] = 0.0
                mujoco.mj_step(m, d, nstep=nstep)
            else:
                # Substeps needed at the slew rate; the rate is chosen so the
                # setpoint lands on the target at the end of the last one.
                ramp = min(nstep, math.ceil(abs(delta) / (self.slew_rate * dt) - 1e-9))
                if ramp > 0:
                    rate = delta / (ramp * dt)
                    d.ctrl[self._steer_act] = min(max(rate, -self.slew_rate), self.slew_rate)
                    mujoco.mj_step(m, d, nstep=ramp)
                d.ctrl[self._steer_act] = 0.0
                if nstep > ramp:
                    mujoco.mj_step(m, d, nstep=nstep - ramp)
        if not self.finite():
            raise control.PhysicsError("physics diverged: NaN or infinite state")
        # Every sensor of the model is a joint position or a frame sensor of
        # a site, body or geom (load_model), so kinematics is all they need:
        # a fraction of mj_forward's cost, which would also run collision
        # and the solver.
        mujoco.mj_kinematics(m, d)
        mujoco.mj_sensorPos(m, d)
