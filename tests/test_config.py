"""Config defaults and strict TOML loading."""

import re

import pytest

from icarl.config import Config, ConfigError, default_learner_config


def write(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_defaults_per_system_and_overrides(tmp_path):
    base = Config.load(None, "indexed")
    assert base.learner == default_learner_config("indexed")
    path = write(tmp_path, """
[learner]
eligibility_decay = 0.9
log_every = 5

[learner.sigma]
start = 0.5

[task]
goal_radius = 2
""")
    c = Config.load(path, "indexed")
    assert c.learner.eligibility_decay == 0.9
    assert c.learner.log_every == 5
    assert c.learner.sigma.start == 0.5
    assert c.learner.sigma.end == default_learner_config("indexed").sigma.end  # untouched
    assert c.task.goal_radius == 2.0 and isinstance(c.task.goal_radius, float)


def test_round_trip_through_dict():
    c = Config.defaults("direct")
    c.learner.beta.tau = 7.0
    assert Config.from_dict(c.to_dict()) == c


@pytest.mark.parametrize("text,match", [
    ("[learner]\nfoo = 1\n", "unknown key 'learner.foo'"),
    ("[learnr]\n", "unknown key 'learnr'"),
    ("[learner.sigma]\nstart = 1\nmid = 2\n", "unknown key 'learner.sigma.mid'"),
    ("[learner]\neligibility_decay = 'high'\n", "'learner.eligibility_decay' must be float"),
    ("[learner]\nlog_every = 2.5\n", "'learner.log_every' must be int"),
    ("[learner]\nlog_every = 99999999999999999999\n", "learner.log_every must be in [1, 32767], got 99999999999999999999"),
    ("[task]\nspeed = -1" + "0" * 400 + "\n", "'task.speed' is out of range, got an integer of 402 digits"),
    ("[learner]\nlog_every = true\n", "'learner.log_every' must be int"),
    ("[learner]\nsigma = 3\n", "'learner.sigma' must be a table"),
    ("[learner]\neligibility_decay = 1.5\n", "eligibility_decay must be in"),
    ("[learner\n", "malformed config file"),
    # NaN compares false with everything; each check must still fail on it
    ("[task]\nspeed = nan\n", "task.speed must be negative and finite"),
    ("[task]\nspeed = 5.0\n", "task.speed must be negative and finite (in/s: the rig backs), got 5.0"),
    ("[task]\ncontrol_period = inf\n", "task.control_period must be positive and at most 60 s"),
    ("[task]\nstart_distance = inf\n", "task.start_distance must exceed task.goal_radius and be at most 10000"),
    ("[task]\nstart_distance = 1e308\n", "task.start_distance must exceed task.goal_radius and be at most 10000"),
    ("[task]\nmax_steps = 40000\n", "task.max_steps must be in [1, 32767], got 40000"),
    ("[kinematic]\nwheelbase = inf\n", "kinematic lengths must be positive and finite, got wheelbase inf, "
                                          "trailer_length 11.0"),
    ("[learner]\ngamma = nan\n", "learner.gamma must be positive and at most 1000000, got nan"),
    ("[learner]\ngamma = -1.0\n", "learner.gamma must be positive and at most 1000000"),
    ("[learner]\ninitial_input_weight = inf\n", "learner.initial_input_weight must be positive and at most 1000000"),
    # values that passed once and then overflowed (a traceback, or weights gone to inf with exit 0)
    ("[learner]\ninitial_output_weight = 1e308\n", "learner.initial_output_weight must be positive and at most"),
    ("[learner]\neligibility_increment = 1e308\n", "learner.eligibility_increment must be positive and at most"),
    ("[learner.sigma]\nstart = 1e308\n", "learner.sigma must be at most 1000000"),
    ("[kinematic]\nsubsteps = 9223372036854775807\n", "kinematic.substeps must be in [1, 10000]"),
    ("[mujoco.noise]\nhitch_range_deg = inf\n", "mujoco.noise.hitch_range_deg must be in [1e-06, 360] (positive"),
    # a traceback in the noise's arithmetic: an overflow, a division by zero
    ("[mujoco.noise]\nhitch_std_deg = 1e308\n", "mujoco.noise.hitch_std_deg must be a non-negative number, at most"),
    ("[mujoco.noise]\ngoal_range_deg = 5e-324\n", "mujoco.noise.goal_range_deg must be in [1e-06, 360]"),
    ("[mujoco]\ntimestep = 1e-300\n", "mujoco.timestep must be at least 1e-06 s"),
    ("[mujoco]\nsettle_time = 1e9\n", "mujoco.settle_time must be in [0, 60] s"),
    ("[mujoco.noise]\nlatency_periods = 100000000000\n", "mujoco.noise.latency_periods must be in [0, 1000]"),
    ("[learner]\neligibility_increment = inf\n", "learner.eligibility_increment must be positive and at most"),
    ("[learner]\nlog_length = 99999999999\n", "learner.log_length must be in [1, 1000000]"),
    ("[learner.sigma]\nstart = nan\n", "learner.sigma must be non-negative and finite"),
    ("[learner.alpha]\nstart = 1.5\n", "learner.alpha must be in [0, 1], got start 1.5, end "),
    ("[learner.beta]\nend = 2.0\n", "learner.beta must be in [0, 1]"),
    ("[learner.input_neighborhood]\nstart = 1e300\n", "learner.input_neighborhood must be at most 1000"),
    ("[mujoco.noise]\nseed = -1\n", "mujoco.noise.seed must be in [0, 4294967295], got -1"),
    # past one 32-bit word it would meet a run's seed: [2**32, 0] seeds numpy as [0, 1] does
    ("[mujoco.noise]\nseed = 4294967296\n", "mujoco.noise.seed must be in [0, 4294967295], got 4294967296"),
])
def test_bad_files_are_rejected_with_the_key_named(tmp_path, text, match):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match=re.escape(match)) as raised:
        Config.load(path, "indexed")
    assert str(path) in str(raised.value)  # a value out of its range too names the file


def test_a_config_nested_thousands_deep_is_malformed_not_a_crash(tmp_path):
    path = write(tmp_path, "x = " + "[" * 50000 + "]" * 50000 + "\n")  # tomllib's recursion gives out
    with pytest.raises(ConfigError, match=re.escape(f"malformed config file {path}: nested too deeply")):
        Config.load(path, "indexed")


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        Config.load(tmp_path / "nope.toml", "indexed")


def test_a_constant_schedule_is_allowed(tmp_path):
    """tau = inf holds a schedule at its start for ever."""
    config = Config.load(write(tmp_path, "[learner.sigma]\ntau = inf\n"), "indexed")
    assert config.learner.sigma(10**6) == config.learner.sigma.start


def test_a_config_file_with_a_byte_order_mark_reads(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes("\ufeff[learner]\nlog_every = 5\n".encode("utf-8"))
    assert Config.load(path, "indexed").learner.log_every == 5
