"""The MuJoCo rig behind the robot interface: placement as the kinematic rig,
readings equal to ground truth with noise off, the slew-limited servo,
determinism, physics divergence as ABORTED, and ``icarl train --rig mujoco``."""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import math
import re
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from icarl.cli import main
from icarl.config import Config, ConfigError
from icarl.rigs import make_rig
from icarl.robot import InitialConditions, Outcome
from icarl.run import setup
from icarl.task import Task, TaskConfig
from icarl.trial import run_trial
from sim.kinematic import KinematicRig
from sim.mujoco_config import MujocoConfig, NoiseConfig
from sim.mujoco_rig import MujocoRig
from sim.truck_env import backing
from sim.truck_physics import packaged_model
from cli_helpers import interrupted_then_resumed


MODEL = packaged_model()


def quiet() -> MujocoConfig:
    return MujocoConfig(noise=NoiseConfig(enabled=False))


@pytest.fixture(scope="module")
def rig():
    with MujocoRig(Task.for_case(1), quiet()) as r:
        yield r


def test_reset_places_the_rig_as_the_kinematic_rig(rig):
    kin = KinematicRig(Task.for_case(1))
    initial = InitialConditions(0.2, -0.5)
    obs, ref = rig.reset(initial), kin.reset(initial)
    a, b = rig.pose(), kin.pose()
    for field in ("truck_x", "truck_y", "trailer_x", "trailer_y", "goal_x", "goal_y"):
        assert getattr(a, field) == pytest.approx(getattr(b, field), abs=1e-6), field
    assert obs.hitch_angle == pytest.approx(ref.hitch_angle, abs=1e-9)
    assert obs.goal_angle == pytest.approx(ref.goal_angle, abs=1e-9)
    assert a.goal_distance == pytest.approx(72.0, abs=1e-6)
    assert rig.substeps == 10


def test_noise_off_readings_are_ground_truth_and_the_rig_backs_at_5_in_per_s(rig):
    rig.reset(InitialConditions(0.0, 0.0))
    start = rig.pose()
    for _ in range(40):  # 2 s straight back
        obs = rig.step(0.0)
        assert obs.hitch_angle == rig.physics.hitch_angle()
        assert obs.goal_angle == rig.pose().goal_angle
    # The refreshed sensors are those a full mj_forward would give.
    full = copy.copy(rig.physics.data.ptr)
    mujoco.mj_forward(rig.physics.model.ptr, full)
    assert np.array_equal(full.sensordata, rig.physics.data.sensordata)
    end = rig.pose()
    travelled = math.hypot(end.truck_x - start.truck_x, end.truck_y - start.truck_y)
    assert travelled == pytest.approx(10.0, rel=0.02)  # 5 in/s for 2 s
    assert end.truck_x < start.truck_x  # backing: toward -x, the goal side
    assert abs(end.truck_y) < 0.01 and abs(obs.hitch_angle) < 1e-3


def test_steering_servo_slews_at_the_configured_rate():
    config = quiet()
    config.slew_rate_deg_s = 300.0
    with MujocoRig(Task.for_case(1), config) as r:
        r.reset(InitialConditions(0.0, 0.0))
        r.step(math.radians(45))
        setpoint = r.physics.data.act[0]
        assert math.degrees(setpoint) == pytest.approx(15.0, abs=1e-6)  # 300 deg/s x 0.05 s
        for _ in range(4):
            r.step(math.radians(45))
        assert math.degrees(r.physics.data.act[0]) == pytest.approx(45.0, abs=1e-6)  # held at the limit
        assert math.degrees(r.physics.steering_angle()) == pytest.approx(45.0, abs=1.0)


def test_same_seed_same_readings_bit_for_bit():
    def run() -> list[tuple[float, float]]:
        with MujocoRig(Task.for_case(1), MujocoConfig(noise=NoiseConfig(seed=3, latency_periods=1))) as r:
            out = [r.reset(InitialConditions(0.1, 0.3))]
            out += [r.step(math.radians(45) * (-1) ** (k // 7)) for k in range(30)]
            return [(o.hitch_angle, o.goal_angle) for o in out]

    first = run()
    assert first == run()
    with MujocoRig(Task.for_case(1), quiet()) as r:
        truth = [r.reset(InitialConditions(0.1, 0.3))]
        truth += [r.step(math.radians(45) * (-1) ** (k // 7)) for k in range(30)]
    assert first != [(o.hitch_angle, o.goal_angle) for o in truth]  # the noise is really on


def test_physics_divergence_aborts_the_trial_and_leaves_the_learner_alone():
    config = Config.defaults("indexed")
    config.mujoco.noise.enabled = False
    task, learner, _ = setup("indexed", 8, 1, config, seed=0)
    rig = make_rig("mujoco", task, config)
    before = [a.copy() for a in learner.arrays()]
    trial_before = learner.trial
    steps = {"n": 0}

    def sabotage(obs) -> None:
        steps["n"] += 1
        if steps["n"] == 5:
            rig.physics.data.qvel[0] = math.nan  # what a diverging solver leaves behind

    result = run_trial(rig, learner, task, InitialConditions(0.0, 0.0), on_step=sabotage)
    assert result.outcome is Outcome.ABORTED
    assert "diverged" in result.message and "step 5" in result.message
    assert learner.trial == trial_before
    for a, b in zip(before[:4], learner.arrays()[:4]):  # weights untouched
        assert np.array_equal(a, b)
    with pytest.raises(RuntimeError):
        rig.step(0.0)
    # The rig recovers for the next trial.
    assert rig.reset(InitialConditions(0.0, 0.0)).outcome is Outcome.RUNNING
    rig.physics.data.qacc_warmstart[:] = 1e30
    rig.physics.data.qvel[:] = 1e12  # MuJoCo's own instability warning (BADQVEL)
    obs = rig.step(0.0)
    assert obs.outcome is Outcome.ABORTED and "mjWARN" in obs.message


def test_a_divergence_while_settling_at_reset_aborts_the_trial_and_hides_no_later_one():
    with MujocoRig(Task.for_case(1), quiet()) as rig:
        gravity = rig.physics.model.opt.gravity.copy()
        rig.physics.model.opt.gravity[2] = -1e30
        obs = rig.reset(InitialConditions(0.1, 0.2))
        assert obs.outcome is Outcome.ABORTED and "while the rig settled" in obs.message and "mjWARN" in obs.message
        with pytest.raises(RuntimeError):
            rig.step(0.0)
        rig.physics.model.opt.gravity[:] = gravity
        assert rig.reset(InitialConditions(0.1, 0.2)).outcome is Outcome.RUNNING
        rig.physics.data.qacc_warmstart[:] = 1e30
        rig.physics.data.qvel[:] = 1e12
        assert rig.step(0.0).outcome is Outcome.ABORTED  # MuJoCo's warning count was cleared, so this one shows


def test_a_model_that_diverges_or_sinks_as_it_settles_is_refused(tmp_path, capsys):
    # The settled axle height is the drive's rolling radius: sunk 72 %, the drive would spin 3.6 times too fast.
    config = tmp_path / "long.toml"
    config.write_text("[task]\ncontrol_period = 0.05\n[mujoco]\ntimestep = 0.05\n")
    assert main(["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--config", str(config),
                 "--out", str(tmp_path / "run")]) == 2
    sunk = ("the wheels sink 72.5 % of their radius into the floor after settling for 0.1 s (at most 5 %): a "
            "shorter mujoco.timestep than 0.05 s, a longer mujoco.settle_time, or stiffer contacts in the model")
    assert capsys.readouterr().err == f"icarl train: error: {sunk}\n"
    # with no settle at reset the rig is still tried on its wheels
    config.write_text("[task]\ncontrol_period = 0.05\n[mujoco]\ntimestep = 0.05\nsettle_time = 0.0\n")
    assert main(["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--config", str(config),
                 "--out", str(tmp_path / "run")]) == 2
    assert capsys.readouterr().err == f"icarl train: error: {sunk}\n"
    # the time settled is what place() ran: whole physics steps, at least one
    config.write_text("[task]\ncontrol_period = 0.05\n[mujoco]\ntimestep = 0.025\nsettle_time = 0.001\n")
    assert main(["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--config", str(config),
                 "--out", str(tmp_path / "run")]) == 2
    assert "into the floor after settling for 0.025 s (at most 5 %)" in capsys.readouterr().err
    # a model its steering servo lifts off its wheels: no timestep would help
    lifted = tmp_path / "lifted.xml"
    text = MODEL.read_text()
    assert text.count('kp="2" actrange') == 1 and text.count('forcerange="-0.3 0.3"') == 1
    lifted.write_text(text.replace('kp="2" actrange', 'kp="300" actrange').replace('forcerange="-0.3 0.3"',
                                                                                  'forcerange="-1e12 1e12"'))
    config.write_text(f"[mujoco]\nmodel = '{lifted}'\n")
    assert main(["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--config", str(config),
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert re.fullmatch(r"icarl train: error: the axles stand \d+\.\d % of the wheel radius too high after settling "
                        r"for 0\.1 s \(at most 5 % off the radius\): the model does not rest on its wheels; check its "
                        r"actuators' gains and force ranges, or give a longer mujoco.settle_time\n", err), err
    unsettled = MujocoRig(Task.for_case(1), MujocoConfig(settle_time=0.0, noise=NoiseConfig(enabled=False)))
    assert unsettled.physics.drive_command(-5.0) == -5.0 * 0.0254 / unsettled.physics._wheel_radius_m  # geometric
    unsettled.close()
    text = MODEL.read_text()
    for old, new in (('integrator="implicitfast"', 'integrator="Euler"'), ('kp="2" actrange', 'kp="1e5" actrange'),
                     ('forcerange="-0.3 0.3"', "")):
        assert old in text
        text = text.replace(old, new)
    unstable = tmp_path / "unstable.xml"
    unstable.write_text(text)
    config.write_text(f"[mujoco]\nmodel = '{unstable}'\n")
    assert main(["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--config", str(config),
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("icarl train: error: the model diverges as it settles on its wheels at mujoco.timestep "
                          "0.005 s (") and "mjWARN_BADQACC" in err and err.count("\n") == 1, err
    assert "(Nan, Inf or huge value in QACC at DOF" in err and err.count("Nan, Inf") == 1, err  # MuJoCo's words
    assert not (tmp_path / "run" / "summary.json").exists()


def test_a_model_that_diverges_as_it_settles_is_one_line_on_the_terminal(tmp_path):
    """In a process of its own, as a user runs it: MuJoCo's own warning of the
    instability (which dm_control logs, and pytest's log capture would hide)
    is not a second line beside the error."""
    text = MODEL.read_text()
    for old, new in (('integrator="implicitfast"', 'integrator="Euler"'), ('kp="2" actrange', 'kp="1e5" actrange'),
                     ('forcerange="-0.3 0.3"', "")):
        text = text.replace(old, new)
    unstable, config = tmp_path / "unstable.xml", tmp_path / "c.toml"
    unstable.write_text(text)
    config.write_text(f"[mujoco]\nmodel = '{unstable}'\n")
    done = subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--rig", "mujoco", "--trials", "1",
                           "--no-progress", "--config", str(config), "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr.startswith("icarl train: error: the model diverges as it settles") and \
        done.stderr.count("\n") == 1, done.stderr


def test_mujoco_warnings_other_than_an_unstable_simulation_are_still_logged(caplog):
    from sim import truck_physics

    with caplog.at_level(logging.WARNING):
        truck_physics._warning(b"Nan, Inf or huge value in QACC at DOF 8. The simulation is unstable. Time = 0.0250.")
        truck_physics._warning(b"Too many contacts")
    assert [r.getMessage() for r in caplog.records] == ["Too many contacts"]


def test_a_mujoco_warning_in_a_checked_step_goes_into_the_error_not_the_log(caplog):
    """A singular model (negative armature) logged MuJoCo's warning of it,
    and dm_control's line saying the state is invalid, beside the error."""
    from dm_control.rl import control

    from sim import truck_physics

    physics = truck_physics.TruckPhysics.load()
    try:
        with caplog.at_level(logging.WARNING):
            with pytest.raises(control.PhysicsError) as raised:
                with physics.check_invalid_state():
                    with physics.check_invalid_state():  # nested, as a reset's settle is: said once
                        truck_physics._warning(b"Too many contacts")
                        physics.data.ptr.warning[mujoco.mjtWarning.mjWARN_CONTACTFULL].number += 1
        assert str(raised.value).endswith("mjWARN_CONTACTFULL (Too many contacts)"), raised.value
        assert caplog.records == []
    finally:
        physics.free()


def test_the_rig_and_the_environment_take_the_same_timesteps():
    # 1e-7 off a whole number of timesteps: dm_control's Environment refuses it, so the rig does too
    odd = MujocoConfig(timestep=0.05 / 10.000001, noise=NoiseConfig(enabled=False))
    with pytest.raises(ConfigError, match="whole number of mujoco.timestep"):
        MujocoRig(Task.for_case(1), odd)
    with pytest.raises(ConfigError, match="whole number of mujoco.timestep"):
        backing(config=odd)


def test_a_copied_or_unpickled_physics_keeps_its_servo_and_rolling_radius():
    import pickle

    from sim.truck_physics import TruckPhysics

    physics = TruckPhysics.load("", 0.005, math.inf)  # ideal steering, not the class's 400 deg/s
    physics.place(InitialConditions(0.1, 0.2), 72.0, 0.1, -5.0)
    physics.set_steering(0.5)
    for other in (physics.copy(), pickle.loads(pickle.dumps(physics))):
        assert other.slew_rate == math.inf and other.drive_command(-5.0) == physics.drive_command(-5.0)
        other.step(10)
        assert other.steering_angle() == pytest.approx(0.5, abs=1e-6)  # the target came along, and moved at once


def test_bad_mujoco_config_is_rejected_by_name():
    for change, text in [({"timestep": 0.0}, "timestep"), ({"slew_rate_deg_s": -1.0}, "slew_rate"),
                         ({"timestep": 0.003}, "whole number")]:
        config = quiet()
        for k, v in change.items():
            setattr(config, k, v)
        with pytest.raises(ConfigError, match=text):
            MujocoRig(Task.for_case(1), config)
    config = quiet()
    config.noise.hitch_std_deg = -0.1
    with pytest.raises(ConfigError, match="hitch_std_deg"):
        MujocoRig(Task.for_case(1), config)
    config = quiet()
    config.slew_rate_deg_s = 1e-310  # positive, but a ramp of inf physics steps
    with pytest.raises(ConfigError, match="slew_rate_deg_s must be at least 1"):
        MujocoRig(Task.for_case(1), config)


def test_a_task_beyond_the_model_is_refused_not_capped():
    # The drive's control range and the steering limit would silently cap
    # them, and the rig would no longer run the task it was given.
    for change, text in [({"speed": -30.0}, r"task.speed -30 in/s is beyond the model's drive, which reaches 19\.95"),
                         ({"speed": -20.0}, r"task.speed -20 in/s"),  # the settled wheels need 20.05 rad/s of 20
                         ({"steering_angle_deg": 60.0}, "task.steering_angle_deg 60 is beyond the model's steering "
                                                        "limit of 45.00 deg")]:
        task = Task.for_case(1, TaskConfig(**change))
        with pytest.raises(ConfigError, match=text):
            MujocoRig(task, quiet())
        with pytest.raises(ConfigError, match=text):
            backing(task=task)
    rig = MujocoRig(Task.for_case(1, TaskConfig(speed=-19.9, steering_angle_deg=45.0)), quiet())
    rig.reset(InitialConditions(0.0, 0.0))
    assert abs(rig.physics.data.ctrl[rig.physics._drive_act]) <= 20.0  # the command the servo is held to
    rig.close()


def test_a_rig_before_its_first_reset_and_after_close_says_so():
    rig = MujocoRig(Task.for_case(1), quiet())
    with pytest.raises(RuntimeError, match="before the first reset"):
        rig.step(0.0)
    rig.reset(InitialConditions(0.0, 0.0))
    rig.close()
    rig.close()  # (twice is no error)
    for use in (lambda: rig.reset(InitialConditions(0.0, 0.0)), lambda: rig.step(0.0), rig.pose,
                lambda: rig.render_frame(8, 8)):
        with pytest.raises(RuntimeError, match="the MuJoCo rig is closed"):
            use()


def test_icarl_train_runs_on_the_mujoco_rig(tmp_path, capsys):
    assert main(["train", "--rig", "mujoco", "--trials", "2", "--no-progress", "--out", str(tmp_path / "run")]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["rig"] == "mujoco" and summary["config"]["mujoco"]["slew_rate_deg_s"] == 400.0
    assert summary["model_sha256"] == hashlib.sha256(MODEL.read_bytes()).hexdigest()
    physics = MujocoRig(Task.for_case(1)).physics  # the default servo: 400 deg/s, in the model's command range too
    assert physics.slew_rate == pytest.approx(math.radians(400.0))
    np.testing.assert_allclose(physics.model.actuator_ctrlrange[physics._steer_act], [-math.radians(400.0),
                                                                                       math.radians(400.0)])
    physics.free()
    for toml, text in [("[mujoco.noise]\ngoal_std_deg = -1.0\n", "goal_std_deg"),
                       ("[mujoco]\nslew_rate_deg_s = 0.0\n", "slew_rate_deg_s"),
                       ("[mujoco]\ntimestep = -0.005\n", "timestep"),
                       (f"[mujoco]\nmodel = '{tmp_path / 'missing.xml'}'\n", "not found")]:
        path = tmp_path / "bad.toml"
        path.write_text(toml)
        capsys.readouterr()
        code = main(["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--config", str(path),
                     "--out", str(tmp_path / "bad")])
        err = capsys.readouterr().err
        assert code == 2 and text in err and len(err.strip().splitlines()) == 1, err


def test_a_resumed_mujoco_run_is_the_uninterrupted_one(tmp_path, monkeypatch):
    """Ctrl-C just after trial 5 ran (the sensor noise's generator has moved
    on, and the learner has learned from it), before it was booked: the
    checkpoint holds the learner, the trials' generator and the noise's
    generator from before it, so the resumed run (noise on, the default) is
    the uninterrupted one."""
    import icarl.train

    real_run_trial, calls = icarl.train.run_trial, []

    def run_trial(*args, **kwargs):
        result = real_run_trial(*args, **kwargs)
        calls.append(None)
        if len(calls) == 5:
            raise KeyboardInterrupt
        return result

    monkeypatch.setattr(icarl.train, "run_trial", run_trial)
    interrupted_then_resumed(tmp_path, monkeypatch, dict(trials=8, rig="mujoco"), trials_done=4)


@pytest.mark.parametrize("timestep", [1.0, 0.003])
def test_a_timestep_the_control_period_does_not_divide_is_named_as_such(tmp_path, capsys, timestep):
    """Said before the model is settled: at a 1 s timestep the settled drive
    came out as -7704 in/s, and the speed was blamed."""
    config = tmp_path / "step.toml"
    config.write_text(f"[mujoco]\ntimestep = {timestep}\n")
    assert main(["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--config", str(config),
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err == (f"icarl train: error: the control period (0.05 s) must be a whole number of mujoco.timestep "
                   f"({timestep} s)\n")


def test_a_model_of_its_own_is_drawn_at_its_own_wheelbase(tmp_path):
    """The recording and the video drew the MuJoCo truck at the kinematic
    wheelbase whatever the model's."""
    from icarl.outline import BodyGeometry
    from icarl.recording import read_entity
    from icarl.rigs import drawn_geometry

    text = MODEL.read_text()
    old = '<body name="steering_link" pos="0.1778 0 0">'
    assert text.count(old) == 1
    longer = tmp_path / "longer.xml"
    longer.write_text(text.replace(old, '<body name="steering_link" pos="0.2032 0 0">'))  # 8 in
    config = Config.defaults("indexed")
    config.mujoco.model = str(longer)
    task = Task.for_case(1)
    with make_rig("mujoco", task, config) as rig:
        assert drawn_geometry("mujoco", rig, config).wheelbase == pytest.approx(8.0)
    with make_rig("kinematic", task, config) as rig:
        assert drawn_geometry("kinematic", rig, config).wheelbase == config.kinematic.wheelbase == 7.0
    # as `icarl train --record` draws it: from behind the rear axle to past the front one
    toml = tmp_path / "longer.toml"
    toml.write_text(f"[mujoco]\nmodel = '{longer}'\n")
    rrd = tmp_path / "run.rrd"
    assert main(["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--config", str(toml),
                 "--out", str(tmp_path / "run"), "--record", str(rrd)]) == 0
    strip = np.array(read_entity(rrd, "/world/rig/truck")[0]["LineStrips2D:strips"][0])
    sides = np.hypot(*np.diff(strip, axis=0).T)
    assert max(sides) == pytest.approx(8.0 + 2 * BodyGeometry().overhang, rel=1e-5)


def test_a_relative_model_path_is_taken_from_the_working_directory(tmp_path, monkeypatch, capsys):
    """As written, in the run's identity too (its SHA-256 covers the file's
    contents): moving a run and its files keeps it the same run. A missing
    one is named with the place looked in."""
    configs = tmp_path / "configs"
    configs.mkdir()
    (configs / "c.toml").write_text('[mujoco]\nmodel = "m.xml"\n')
    (configs / "m.xml").write_text(MODEL.read_text())  # beside the config, which is not where it is looked for
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--out", str(tmp_path / "run")]
    assert main([*argv, "--config", "configs/c.toml"]) == 2
    assert capsys.readouterr().err == f"icarl train: error: MuJoCo model not found: m.xml (looked for {tmp_path / 'm.xml'})\n"
    monkeypatch.chdir(configs)
    assert main([*argv, "--config", "c.toml"]) == 0
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["config"]["mujoco"]["model"] == "m.xml"


def test_runs_of_other_seeds_draw_independent_noise(tmp_path, capsys):
    """Every run's rig drew the one noise stream of mujoco.noise.seed, so the
    robot analog's runs shared their noise. A run's seed now goes into it:
    the same start read through the rigs of two runs differs by noise alone."""
    task, start = Task.for_case(1), InitialConditions(0.2, -0.3)
    readings = {}
    for seed in (None, 1, 1, 2):
        with MujocoRig(task, MujocoConfig(), seed=seed) as rig:
            obs = [rig.reset(start)] + [rig.step(0.0) for _ in range(3)]
        readings.setdefault(seed, []).append([(o.hitch_angle, o.goal_angle) for o in obs])
    assert readings[1][0] == readings[1][1]  # the same run's noise, bit for bit
    assert readings[1][0] != readings[2][0] and readings[None][0] not in (readings[1][0], readings[2][0])
    with MujocoRig(task, MujocoConfig()) as rig:  # no run: the noise seed alone, as the environment's
        assert rig.noise.rng.bit_generator.state == np.random.default_rng(0).bit_generator.state
    # a run made when the noise seed alone seeded it is another experiment
    argv = ["train", "--rig", "mujoco", "--trials", "1", "--no-progress", "--out", str(tmp_path / "run")]
    assert main(argv) == 0
    summary = tmp_path / "run" / "summary.json"
    data = json.loads(summary.read_text())
    assert data["noise_seed"] == "mujoco.noise.seed and the run's seed"
    del data["noise_seed"]
    summary.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(argv) == 2
    assert capsys.readouterr().err == (f"icarl train: error: {tmp_path / 'run'} holds a run made by an earlier icarl, "
                                       "which did not record the seeding of the sensor noise: it cannot be reused; "
                                       f"give another --out, or delete {summary}\n")
    # one that differs in more than that is of another experiment, as before
    data["seed"] = 7
    summary.write_text(json.dumps(data))
    assert main(argv) == 2
    assert "holds a finished run of another experiment (seed, seeding of the sensor noise differ)" in \
        capsys.readouterr().err
    # train gives the rig its --seed: its trials are those of a rig of that run seed
    assert main(["train", "--rig", "mujoco", "--trials", "2", "--seed", "4", "--no-progress",
                 "--out", str(tmp_path / "seed4")]) == 0
    lengths = json.loads((tmp_path / "seed4" / "summary.json").read_text())["lengths"]
    by_rig = {}
    for rig_seed in (4, None):
        config = Config.defaults("indexed")
        task, learner, rng = setup("indexed", 8, 1, config, 4)
        with MujocoRig(task, config.mujoco, seed=rig_seed) as rig:
            by_rig[rig_seed] = [run_trial(rig, learner, task, task.sample_initial(rng)).steps for _ in range(2)]
    assert lengths == by_rig[4] != by_rig[None]


def test_a_warning_as_the_rig_is_placed_is_found_after_an_earlier_one(monkeypatch):
    """The check compared MuJoCo's warning counts with those from before the
    reset zeroed them: after a trial that warned, a warning at the pose went
    unseen."""
    from dm_control.rl import control

    from sim.truck_physics import TruckPhysics

    physics = TruckPhysics.load()
    try:
        warnings = physics.data.ptr.warning
        warnings[mujoco.mjtWarning.mjWARN_BADQACC].number = 5  # left by an earlier trial's divergence
        put = physics._put

        def warning_at_the_pose(*args):
            put(*args)
            warnings[mujoco.mjtWarning.mjWARN_BADQACC].number += 1

        monkeypatch.setattr(physics, "_put", warning_at_the_pose)
        with pytest.raises(control.PhysicsError, match="mjWARN_BADQACC"):
            physics.place(InitialConditions(0.0, 0.0), 72.0)
    finally:
        physics.free()
