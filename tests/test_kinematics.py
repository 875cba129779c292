"""The kinematic rig against independent facts of the spec's model."""

import math

import numpy as np
import pytest

from icarl.robot import InitialConditions, Outcome
from icarl.task import Task
from sim import kinematics
from sim.kinematic import KinematicConfig, KinematicRig

L0, L1 = 7.0, 11.0


def test_straight_backing_reaches_goal_in_expected_steps():
    task = Task.for_case(1)
    rig = KinematicRig(task)
    obs = rig.reset(InitialConditions(0.0, 0.0))
    while obs.outcome is Outcome.RUNNING:
        obs = rig.step(0.0)
        pose = rig.pose()
        assert abs(pose.truck_y) < 1e-12 and abs(pose.trailer_y) < 1e-12
        assert obs.hitch_angle == 0.0 and abs(obs.goal_angle) < 1e-12
    # 72 in less the 3 in radius at 5 in/s * 0.05 s = 0.25 in per step.
    assert obs.outcome is Outcome.SUCCESS
    assert obs.step == round((72.0 - 3.0) / 0.25) == 276
    assert rig.pose().goal_distance == pytest.approx(3.0, abs=1e-9)


def _state(x: float, y: float, th0: float, th1: float) -> np.ndarray:
    state = np.zeros(kinematics.STATE_SIZE)
    kinematics.set_pose(state, x, y, th0, th0 - th1)
    return state


def _pose(state: np.ndarray) -> np.ndarray:
    """(x, y, th0, th1) of a state."""
    return np.array([state[0], state[1], state[2], state[2] - kinematics.hitch(state)])


def _hitch_after(hitch0: float, phi: float, speed: float, seconds: float) -> float:
    state = _state(L1, 0.0, hitch0, 0.0)
    for _ in range(round(seconds / 0.05)):
        kinematics.drive(state, phi, speed, 0.05, L0, L1, 1)
    return kinematics.hitch(state)


def test_forward_hitch_converges_to_on_axle_steady_state():
    phi = math.radians(20)
    steady = math.asin(L1 * math.tan(phi) / L0)
    assert math.degrees(steady) == pytest.approx(34.9, abs=0.1)
    for start in (0.0, math.radians(-30), math.radians(80)):
        assert _hitch_after(start, phi, +5.0, 60.0) == pytest.approx(steady, abs=1e-6)


def test_backing_diverges_from_the_steady_state():
    phi = math.radians(20)
    steady = math.asin(L1 * math.tan(phi) / L0)
    # The steady state is an equilibrium both ways...
    assert _hitch_after(steady, phi, -5.0, 1.0) == pytest.approx(steady, abs=1e-9)
    # ...but backing, a small offset grows instead of dying out.
    for offset in (+0.01, -0.01):
        # Linearized, the offset grows as exp((|v| / L1) cos(h*) t): x4.4 in 4 s.
        dev = [abs(_hitch_after(steady + offset, phi, -5.0, t) - steady) for t in (1.0, 2.0, 4.0, 8.0)]
        assert abs(offset) < dev[0] < dev[1] < dev[2] < dev[3]
        assert dev[2] > 4 * abs(offset) and dev[3] > 0.1
        forward = abs(_hitch_after(steady + offset, phi, +5.0, 4.0) - steady)
        assert forward < abs(offset) / 4


def test_substeps_change_only_the_rounding():
    """The maps are exact per period, so 256 sub-periods of them agree with
    one period to rounding after 1000 bang-bang steps; the carried cos/sin
    of th0 stay those of th0."""
    rng = np.random.default_rng(0)
    phis = rng.choice([-1.0, 1.0], 1000) * math.radians(45)

    def trajectory(substeps):
        state = _state(L1, 0.0, 0.1, 0.0)
        points = []
        for phi in phis:
            kinematics.drive(state, phi, -5.0, 0.05, L0, L1, substeps)
            points.append(kinematics.trailer_point(state, L1) + (_pose(state)[3],))
            drift = np.abs(state[3:5] - [math.cos(state[2]), math.sin(state[2])]).max()
            assert drift < (1e-13 if substeps == 1 else 1e-10)
        return np.array(points)

    coarse, fine = trajectory(1), trajectory(256)
    # Backing amplifies rounding; the bound stated in sim/kinematics.py.
    assert np.abs(coarse[:, :2] - fine[:, :2]).max() < 1e-8
    assert np.abs(coarse[:, 2] - fine[:, 2]).max() < 1e-9


# Steering angles on both sides of atan(L0 / L1) = 32.47 deg, where the
# hitch matrix switches from cos/sin to cosh/sinh, and straight.
@pytest.mark.parametrize("phi_deg", [45.0, -45.0, 20.0, math.degrees(math.atan(L0 / L1)), 0.0])
@pytest.mark.parametrize("v", [-5.0, 5.0])
def test_exact_maps_match_the_differential_equations(phi_deg, v):
    """The closed-form truck arc and hitch map agree with fine RK4 on all
    four equations over 2 s."""
    phi = math.radians(phi_deg)
    state = _state(L1, 0.0, 0.3, -0.2)
    for _ in range(40):
        kinematics.drive(state, phi, v, 0.05, L0, L1, 1)
    pose = _pose(state)

    def f(s):
        return np.array([v * math.cos(s[2]), v * math.sin(s[2]), v / L0 * math.tan(phi),
                         v / L1 * math.sin(s[2] - s[3])])

    s = np.array([L1, 0.0, 0.3, -0.2])
    h = 2.0 / 4000
    for _ in range(4000):
        k1 = f(s); k2 = f(s + h / 2 * k1); k3 = f(s + h / 2 * k2); k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(pose, s, atol=1e-10)


@pytest.mark.parametrize("case", [1, 2])
def test_initial_placement_is_exact(case):
    task = Task.for_case(case)
    rig = KinematicRig(task)
    rng = np.random.default_rng(3)
    for _ in range(50):
        initial = task.sample_initial(rng)
        obs = rig.reset(initial)
        pose = rig.pose()
        assert pose.goal_distance == pytest.approx(72.0, abs=1e-12)
        assert obs.hitch_angle == pytest.approx(initial.hitch_angle, abs=1e-12)
        assert obs.goal_angle == pytest.approx(initial.goal_angle, abs=1e-12)
        assert math.hypot(pose.truck_x - pose.trailer_x, pose.truck_y - pose.trailer_y) == pytest.approx(L1)
        assert obs.step == 0


def test_wrap_at_plus_minus_180():
    pi = math.pi
    assert kinematics.wrap(pi) == pi
    assert kinematics.wrap(-pi) == pi
    assert kinematics.wrap(3 * pi) == pytest.approx(pi)
    assert kinematics.wrap(0.0) == 0.0
    assert kinematics.wrap(pi + 0.1) == pytest.approx(-pi + 0.1)
    assert kinematics.wrap(-pi - 0.1) == pytest.approx(pi - 0.1)
    assert kinematics.wrap(2 * pi) == pytest.approx(0.0, abs=1e-15)
    for a in np.linspace(-20, 20, 401):
        w = kinematics.wrap(a)
        assert -pi < w <= pi
        assert math.cos(w) == pytest.approx(math.cos(a)) and math.sin(w) == pytest.approx(math.sin(a))


def test_wrap_stays_in_range_at_the_last_ulps():
    """Rounding put some angles a few ulps past pi (-pi + 2 pi k just above
    or below, hundreds of radians) out of (-pi, pi]."""
    pi, outside = math.pi, []
    for k in range(-200, 201):
        for base in (pi + k * kinematics.TWO_PI, k * pi):
            for direction in (np.inf, -np.inf):
                a = base
                for _ in range(40):
                    w = kinematics.wrap(float(a))
                    if not -pi < w <= pi:
                        outside.append((float(a), w))
                    a = np.nextafter(a, direction)
    assert outside == []
    assert kinematics.wrap(float(np.nextafter(pi, 4.0))) == pi  # was -pi


def test_goal_angle_wraps_behind_the_trailer():
    """Case 2 draws goal angles up to +-180 deg: +180 and -180 are the same place."""
    rig = KinematicRig(Task.for_case(2))
    a = rig.reset(InitialConditions(0.0, math.pi))
    goal_a = rig.pose().goal_x, rig.pose().goal_y
    b = rig.reset(InitialConditions(0.0, -math.pi))
    goal_b = rig.pose().goal_x, rig.pose().goal_y
    assert a.goal_angle == b.goal_angle == pytest.approx(math.pi)
    np.testing.assert_allclose(goal_a, goal_b, atol=1e-12)
    assert goal_a[0] == pytest.approx(72.0)  # straight ahead of the trailer


def test_step_after_end_is_an_error():
    rig = KinematicRig(Task.for_case(1))
    with pytest.raises(RuntimeError, match="before the first reset"):
        rig.step(0.0)
    with pytest.raises(RuntimeError, match="before the first reset"):
        rig.pose()
    obs = rig.reset(InitialConditions(0.0, 0.0))
    while not obs.outcome.ended:
        obs = rig.step(0.0)
    with pytest.raises(RuntimeError):
        rig.step(0.0)


def test_steering_beyond_the_range_is_clipped_and_a_non_finite_one_aborts():
    """As the MuJoCo rig's servo does: past 90 deg, tan(phi) would turn the
    truck the other way; NaN would end the trial as a failure to learn from."""
    task = Task.for_case(1)
    start = InitialConditions(0.1, -0.2)
    limit = task.steering_angle
    for beyond, at in ((2.0, limit), (10.0, limit), (-3.0, -limit)):
        a, b = KinematicRig(task), KinematicRig(task)
        a.reset(start), b.reset(start)
        assert a.step(beyond) == b.step(at)
        assert a.pose() == b.pose()
    rig = KinematicRig(task)
    rig.reset(start)
    for bad in (math.nan, math.inf):
        rig.reset(start)
        obs = rig.step(bad)
        assert obs.outcome is Outcome.ABORTED and "steering angle is not finite" in obs.message
        with pytest.raises(RuntimeError, match="after the trial ended"):
            rig.step(0.0)


def test_a_kinematic_config_built_in_python_is_checked_as_a_file_would_be():
    from icarl.config import ConfigError

    for config, key in ((KinematicConfig(trailer_length=0.0), "kinematic lengths"),
                        (KinematicConfig(wheelbase=-7.0), "kinematic lengths"),
                        (KinematicConfig(substeps=0), "kinematic.substeps"),
                        (KinematicConfig(substeps=2.5), "'kinematic.substeps' must be int")):
        with pytest.raises(ConfigError, match=key):
            KinematicRig(Task.for_case(1), config)
    # numpy's numbers are numbers (a script's np.int64 sub-period count), its bools are not
    rig = KinematicRig(Task.for_case(1), KinematicConfig(substeps=np.int64(4), wheelbase=np.float32(7.0)))
    assert rig.reset(InitialConditions(0.0, 0.0)).outcome is Outcome.RUNNING
    with pytest.raises(ConfigError, match="'kinematic.substeps' must be int"):
        KinematicRig(Task.for_case(1), KinematicConfig(substeps=np.bool_(True)))


def test_substeps_config_changes_nothing_visible():
    task = Task.for_case(1)
    a, b = KinematicRig(task), KinematicRig(task, KinematicConfig(substeps=8))
    for rig in (a, b):
        rig.reset(InitialConditions(0.1, -0.2))
        for k in range(100):
            rig.step(math.radians(45) * (1 if k % 10 < 5 else -1))
    assert a.pose().trailer_x == pytest.approx(b.pose().trailer_x, abs=1e-7)


def test_a_goal_dead_behind_reads_plus_pi_even_from_a_negative_zero():
    # (-pi, pi]: atan2 gives -pi for a cross product of -0.0 (sin th0 = -0.0,
    # the goal straight ahead of the trailer); the learner's input would
    # flip from +1 to -1 and select another neuron.
    state = np.array([11.0, 0.0, -0.0, 1.0, -0.0, 0.0, 1.0])
    assert kinematics.sense(state, 72.0, 0.0, 11.0)[1] == math.pi


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    return np.abs(got - want) / np.spacing(np.maximum(np.abs(want), np.finfo(float).tiny))


def test_the_arithmetic_arctangent_is_within_two_ulp_of_the_c_library():
    rng = np.random.default_rng(0)
    y, x = rng.standard_normal(200_000), rng.standard_normal(200_000)
    wide = 10.0 ** rng.uniform(-30, 30, (2, 200_000))
    t8 = math.tan(math.pi / 8)
    seams = np.array([t8, np.nextafter(t8, 0), np.nextafter(t8, 1), 1.0, np.nextafter(1.0, 0), 1e-300, 0.0])
    ys = np.concatenate([y, y * wide[0], seams, -seams, seams, -seams, np.ones(7), -np.ones(7)])
    xs = np.concatenate([x, x * wide[1], np.ones(7), np.ones(7), -np.ones(7), -np.ones(7), seams, -seams])
    got = np.array([kinematics.arctan2(a, b) for a, b in zip(ys.tolist(), xs.tolist())])
    want = np.array([math.atan2(a, b) for a, b in zip(ys.tolist(), xs.tolist())])
    assert _ulps(got, want).max() <= 2.0
    assert np.mean(got == want) > 0.7  # (not a looser bound that happens to hold)
    for a, b in ((0.0, 1.0), (-0.0, 1.0), (0.0, -1.0), (-0.0, -1.0), (0.0, 0.0), (-0.0, 0.0), (0.0, -0.0),
                 (-0.0, -0.0), (1.0, 0.0), (-1.0, 0.0), (1.0, -0.0), (-1.0, -0.0), (1.0, 1.0), (-1.0, -1.0)):
        got_one, want_one = kinematics.arctan2(a, b), math.atan2(a, b)
        assert got_one == want_one and math.copysign(1.0, got_one) == math.copysign(1.0, want_one), (a, b)
    assert math.isnan(kinematics.arctan2(math.nan, 1.0)) and math.isnan(kinematics.arctan2(1.0, math.nan))


@pytest.mark.parametrize("substeps", [1, 3])
def test_rigs_in_lanes_are_each_rig_alone_bit_for_bit(substeps):
    """``step_lanes`` (vectorized) against ``advance`` then ``sense`` (one
    rig): the same numbers, and lanes past ``count`` untouched."""
    from icarl.fast import bang_bang_maps, task_values

    task = Task.for_case(2)
    left, right = bang_bang_maps(task_values(task, KinematicConfig()), substeps)
    rng = np.random.default_rng(1)
    width, count = 37, 35
    lanes, goals = np.zeros((kinematics.STATE_SIZE, width)), np.zeros((2, width))
    for i in range(width):
        state = np.zeros(kinematics.STATE_SIZE)
        goals[:, i] = kinematics.place(state, rng.uniform(-1.5, 1.5), rng.uniform(-3.1, 3.1), 72.0, L1)
        lanes[:, i] = state
    singles = [lanes[:, i].copy() for i in range(width)]
    sensed = np.zeros((3, width))
    for _ in range(200):
        steering = rng.choice([-0.7, 0.7], width)
        kinematics.step_lanes(lanes, steering, count, left, right, substeps, goals, L1, sensed)
        for i in range(count):
            kinematics.advance(singles[i], left if steering[i] > 0 else right, substeps)
            np.testing.assert_array_equal(lanes[:, i], singles[i])
            assert tuple(sensed[:, i]) == kinematics.sense(singles[i], goals[0, i], goals[1, i], L1)
    for i in range(count, width):
        np.testing.assert_array_equal(lanes[:, i], singles[i])
        assert not sensed[:, i].any()
