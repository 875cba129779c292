"""``icarl fidelity``: the MuJoCo rig (noise off) tracks the kinematic rig.

The tolerances asserted here were measured with ``icarl fidelity`` (defaults:
10 s open loop, 100 closed-loop trials, indexed size 8, case 1, seed 0; see
docs/fidelity.md) and are stated there:

* ideal steering, driving forward: every maneuver within 1 in and 2 deg for
  10 s (or until the forward jackknife of full lock);
* ideal steering, backing: within 1 in and 2 deg until the jackknife;
* the slew-limited servo: hitch RMS error under 7 deg, position error under
  1.6 in, every maneuver;
* closed loop: success rates within 10 percentage points, no aborts.
"""

from __future__ import annotations

import json

import pytest

from icarl.cli import main
from icarl.fidelity import DIRECTIONS, MANEUVERS, FidelityArgs, fidelity


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("fidelity")
    fidelity(FidelityArgs(out=out, trials=100, train_trials=1000))
    return out, json.loads((out / "fidelity.json").read_text())


def test_writes_every_maneuver_and_the_figure(report):
    out, data = report
    keys = {f"{d}_{m}" for d in DIRECTIONS for m in MANEUVERS}
    for actuators in ("ideal", "servo"):
        assert set(data["open_loop"][actuators]) == keys
        for metrics in data["open_loop"][actuators].values():
            assert {"hitch_rms_deg", "position_rmse_in", "max_position_error_in", "divergence_time_s"} <= set(metrics)
            series = metrics["position_error_in"]
            assert len(series) == round(metrics["duration_s"] / 0.05) + 1 and series[0] < 1e-6
            # times as written: 5.3 s, not 5.300000000000001
            assert metrics["duration_s"] == float(f"{metrics['duration_s']:.6f}")
            assert max(series) == pytest.approx(metrics["max_position_error_in"], abs=1e-4)
    assert (out / "fidelity.png").stat().st_size > 10_000


def test_ideal_actuators_track_forward_within_1_in_and_2_deg(report):
    _, data = report
    for m in MANEUVERS:
        metrics = data["open_loop"]["ideal"][f"forward_{m}"]
        assert metrics["max_position_error_in"] < 1.0, (m, metrics)
        assert metrics["max_hitch_error_deg"] < 2.0, (m, metrics)
        assert metrics["divergence_time_s"] is None
    assert data["open_loop"]["ideal"]["forward_straight"]["duration_s"] == pytest.approx(10.0)


def test_ideal_actuators_track_backing_until_the_jackknife(report):
    _, data = report
    for m in MANEUVERS:
        metrics = data["open_loop"]["ideal"][f"backing_{m}"]
        assert metrics["divergence_time_s"] is None, (m, metrics)
    assert data["open_loop"]["ideal"]["backing_straight"]["duration_s"] == pytest.approx(10.0)
    assert data["open_loop"]["ideal"]["backing_left"]["duration_s"] < 3.0  # full lock jackknifes
    for metrics in data["open_loop"]["ideal"].values():  # and both rigs jackknife within a step
        kinematic, mujoco = metrics["steps_run"]
        assert abs(kinematic - mujoco) <= 1 and round(metrics["duration_s"] / 0.05) == min(kinematic, mujoco)


def test_servo_slew_costs_a_bounded_lag(report):
    _, data = report
    for metrics in data["open_loop"]["servo"].values():
        assert metrics["hitch_rms_deg"] < 7.0 and metrics["max_position_error_in"] < 1.6, metrics
    # The slew limit is what separates the rigs: the ideal servo tracks better.
    assert data["open_loop"]["servo"]["backing_left"]["hitch_rms_deg"] > \
        2 * data["open_loop"]["ideal"]["backing_left"]["hitch_rms_deg"]


def test_closed_loop_success_rates_agree_within_10_points(report):
    _, data = report
    c = data["closed_loop"]
    assert c["trials"] == 100
    assert abs(c["mujoco"]["success_rate"] - c["kinematic"]["success_rate"]) <= 0.10
    assert c["kinematic"]["success_rate"] > 0.5  # a policy worth comparing
    assert c["mujoco"]["aborted"] == 0
    assert abs(c["mujoco"]["mean_length"] - c["kinematic"]["mean_length"]) < 0.1 * c["kinematic"]["mean_length"]


@pytest.mark.parametrize("flags,message", [
    (["--duration", "0"], "--duration must be positive and at most 3600 s, got 0.0"),
    (["--duration", "inf"], "--duration must be positive and at most 3600 s, got inf"),
    (["--duration", "1e9"], "--duration must be positive and at most 3600 s, got 1000000000.0"),
    (["--duration", "nan"], "--duration must be positive and at most 3600 s, got nan"),
    # ran no step, and reported perfect agreement
    (["--duration", "0.01"], "--duration 0.01 s rounds to no whole control period (0.05 s): the maneuvers would"),
    (["--trials", "-1"], "--trials must be non-negative, got -1"),
    (["--train-trials", "0"], "--train-trials must be at least 1, got 0"),
    (["--seed", "-2"], "--seed must be non-negative, got -2"),
    (["--trials", "0", "--record", "x.rrd"], "--record needs --trials of at least 1: it records the closed-loop"),
])
def test_bad_flags_exit_2(tmp_path, capsys, flags, message):
    assert main(["fidelity", "--out", str(tmp_path), *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_record_overlays_both_rigs_per_closed_loop_trial(tmp_path):
    """``--record``: trial k of each rig under its own label, the kinematic
    trailer path equal to the rig's states when the same frozen policy reruns."""
    import numpy as np

    from icarl.config import Config
    from icarl.fast import run_fast
    from icarl.recording import entity_paths, read_entity
    from icarl.robot import InitialConditions
    from icarl.run import setup
    from icarl.trial import run_trial
    from sim.kinematic import KinematicRig

    rrd = tmp_path / "fidelity.rrd"
    args = FidelityArgs(out=tmp_path / "out", duration=0.5, trials=2, train_trials=30, figure=False, record=rrd)
    fidelity(args)
    paths = entity_paths(rrd)
    for label in ("kinematic", "mujoco"):
        assert {f"/world/{label}/truck", f"/world/{label}/trailer_path"} <= paths
        assert sorted({row["trial"] for row in read_entity(rrd, f"/world/{label}/trailer_path")}) == [0, 1]

    config = Config.defaults(args.system)
    task, learner, rng = setup(args.system, args.size, args.case, config, args.seed)
    run_fast(learner, task, task.sample_initials(rng, args.train_trials), config.kinematic)
    learner.learning = False
    last = task.sample_initials(rng, args.trials)[-1]
    rig = KinematicRig(task, config.kinematic)
    states = []
    run_trial(rig, learner, task, InitialConditions(*last), on_step=lambda obs: states.append(rig.pose()))
    recorded = read_entity(rrd, "/world/kinematic/trailer_path")[-1]["LineStrips2D:strips"][0]
    np.testing.assert_allclose(recorded, np.array(states)[:, 4:6], rtol=1e-6)

    # a comparison of other settings does not take the file over (refused before its maneuvers)
    assert main(["fidelity", "--out", str(tmp_path / "out2"), "--duration", "0.5", "--trials", "2",
                 "--train-trials", "31", "--no-figure", "--record", str(rrd)]) == 2
    assert sorted({row["trial"] for row in read_entity(rrd, "/world/kinematic/trailer_path")}) == [0, 1]
    assert not (tmp_path / "out2" / "fidelity.json").exists()


def test_unwritable_record_path(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = main(["fidelity", "--out", str(tmp_path / "o"), "--record", str(blocker / "x.rrd"), "--trials", "1"])
    assert r == 2
    assert capsys.readouterr().err == f"icarl fidelity: error: --record {blocker / 'x.rrd'}: {blocker} is not a folder\n"
    assert not (tmp_path / "o").exists()


def test_a_reset_that_diverges_stops_the_comparison_by_name():
    import numpy as np

    from icarl.errors import UserError
    from icarl.fidelity import trace
    from icarl.robot import InitialConditions
    from icarl.task import Task
    from sim.mujoco_config import MujocoConfig, NoiseConfig
    from sim.mujoco_rig import MujocoRig

    with MujocoRig(Task.for_case(1), MujocoConfig(noise=NoiseConfig(enabled=False))) as rig:
        rig.physics.model.opt.gravity[2] = -1e30  # the settle at reset blows up
        with pytest.raises(UserError, match="fidelity run aborted: MuJoCo physics diverged while the rig settled"):
            trace(rig, InitialConditions(0.0, 0.0), np.zeros(5))


@pytest.mark.parametrize("name,value,model", [("wheelbase", "9.0", "7"), ("trailer_length", "12.0", "11")])
def test_a_kinematic_truck_of_another_size_is_refused(tmp_path, capsys, name, value, model):
    """It compared a 9 in truck with the model's 7 in one and reported the
    difference as the MuJoCo rig's fidelity."""
    config = tmp_path / "config.toml"
    config.write_text(f"[kinematic]\n{name} = {value}\n")
    assert main(["fidelity", "--trials", "0", "--no-figure", "--no-progress", "--config", str(config),
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err == (f"icarl fidelity: error: kinematic.{name} is {float(value):g} in but the MuJoCo model's is {model} "
                   f"in: the comparison needs one truck on both rigs (set kinematic.{name} = {model}, or give a "
                   "model of that size)\n")
    assert not (tmp_path / "out").exists()


def test_the_report_records_what_made_it_and_no_figure_of_another(tmp_path):
    import hashlib

    from icarl import NUMERICS, __version__
    from icarl.config import Config
    from sim.truck_physics import packaged_model

    out = tmp_path / "out"
    out.mkdir()
    from cli_helpers import killed_mid_write

    for name in ("fidelity.json", "fidelity.png"):  # a comparison killed while writing them left these
        killed_mid_write(out / name)
    assert main(["fidelity", "--out", str(out), "--duration", "0.5", "--trials", "0", "--seed", "4",
                 "--no-progress"]) == 0
    assert (out / "fidelity.png").exists() and not list(out.glob("*.tmp"))
    data = json.loads((out / "fidelity.json").read_text())
    assert (data["version"], data["numerics"], data["seed"]) == (__version__, NUMERICS, 4)
    assert data["config"] == Config.defaults("indexed").to_dict()
    assert data["model_sha256"] == hashlib.sha256(packaged_model().read_bytes()).hexdigest()
    # a comparison without its figure does not leave the last one's beside its report
    assert main(["fidelity", "--out", str(out), "--duration", "0.25", "--trials", "0", "--no-figure",
                 "--no-progress"]) == 0
    assert not (out / "fidelity.png").exists()
    assert json.loads((out / "fidelity.json").read_text())["seed"] == 0


def test_a_directory_another_icarl_process_works_in_is_refused(tmp_path, capsys):
    """As train and reproduce refuse it: two writers would mix their files."""
    from icarl.io import directory_lock

    out = tmp_path / "out"
    out.mkdir()
    with directory_lock(out):  # held by this process's other open file: flock is per open file
        assert main(["fidelity", "--out", str(out), "--duration", "0.25", "--trials", "0", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{out} is in use by another icarl process" in err, err
    assert sorted(p.name for p in out.iterdir()) == [".lock"]
