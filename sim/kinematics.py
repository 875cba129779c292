"""Compiled kinematics of the on-axle truck and trailer (spec section 1).

These kernels are the single implementation of the rig equations. The
step-by-step :class:`sim.kinematic.KinematicRig` calls them one period at a
time from Python; the fast experiment path (``icarl.fast``) calls the same
functions inside one compiled loop.

The equations (inches, radians; v signed, negative backs)::

    dx/dt   = v cos(th0)
    dy/dt   = v sin(th0)
    dth0/dt = (v / L0) tan(phi)
    dth1/dt = (v / L1) sin(th0 - th1)

(x, y) is the truck rear-axle midpoint, which is also the hitch point; th0
and th1 are the truck and trailer headings and psi = th0 - th1 is the hitch
angle.

**Integration: exact per control period.** With phi held over a period:

* th0 is linear in time, so the truck drives a circular arc: its chord
  has length v h sinc(dth0 / 2) and points along the heading half-way
  through the turn (:func:`steering_geometry`);
* psi obeys the autonomous equation dpsi/dt = a - b sin(psi), with
  a = v tan(phi) / L0 and b = v / L1. With u = tan(psi / 2) this is the
  Riccati equation du/dt = (a / 2)(1 + u^2) - b u, which is linear in
  homogeneous form: u = q1 / q2 with dq/dt = M q,
  M = [[-b/2, a/2], [-a/2, b/2]]. Over a period q is multiplied by the
  constant matrix exp(h M) (closed form, since M^2 = (b^2 - a^2) / 4 I).

Bang-bang steering takes two values, so the fast path computes their maps
once per call, for all its runs (:func:`steering_geometry`), and then each period is two fixed
rotations of (cos th0, sin th0) and one fixed 2 x 2 product for q, with no
trigonometric call (the step-by-step rig, :func:`drive`, recomputes the map
of its steering angle every period); sensing (:func:`sense`) takes two
arctangents (:func:`arctan2`) and a square root. ``substeps`` splits a
period into equal sub-periods of the same exact maps, which changes only
the rounding: ``tests/test_kinematics.py`` asserts that one and 256
sub-periods agree within 1e-8 in and 1e-9 rad after 1000 bang-bang periods,
and checks the maps against fine RK4 on the equations above within 1e-10.

State vector (:data:`STATE_SIZE` entries)::

    [x, y, th0, cos th0, sin th0, sin(psi / 2), cos(psi / 2)]

The carried cosines and sines follow th0 by rotation and drift from it by
rounding only; q is rescaled to unit length every sub-period.

**One implementation, one rig or many.** The equations are functions of
numbers (:func:`sub_period`, :func:`readings`, :func:`placement`), inlined
into the kernels that take one state vector (:func:`advance`, :func:`sense`,
:func:`place`: the step-by-step rig and the learner's trial loop) and into
:func:`step_lanes`, which moves many rigs a period at once with their state
vectors as the columns of one array. Its loop has no branch and no call
(the arctangent is :func:`arctan2`, arithmetic only), so LLVM runs it four
lanes to an AVX2 instruction; the numbers are those of the one-rig kernels,
bit for bit (``tests/test_kinematics.py``), since vector and scalar
arithmetic round alike.
"""

from __future__ import annotations

import math

import numpy as np
from sim.jit import inline_rig_kernel, rig_kernel

STATE_SIZE = 7
"""Entries of the state vector (see the module docstring)."""
TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / TWO_PI
# pi, pi/2 and pi/4 as a double plus the double nearest the rest, so that
# pi - a comes out as (rest - a) + double, rounded near the true value.
_PI_REST = 1.2246467991473532e-16
_HALF_PI, _HALF_PI_REST = 0.5 * math.pi, 0.5 * _PI_REST
_QUARTER_PI, _QUARTER_PI_REST = 0.25 * math.pi, 0.25 * _PI_REST
_TAN_PI_8 = math.tan(math.pi / 8.0)
# atan(t) = t + t s P(s), s = t^2, for |t| <= tan(pi / 8): P by mpmath's
# chebyfit of degree 10 in s, 7e-18 relative error before rounding (the
# coefficients as doubles), so the rounding of the arithmetic sets the error.
_A0, _A1, _A2, _A3, _A4, _A5 = (-0.3333333333333333, 0.1999999999999552, -0.14285714284666542,
                                0.11111111015256361, -0.09090904578123903, 0.07692183190826087)
_A6, _A7, _A8, _A9, _A10 = (-0.06664511447381948, 0.0585814891280221, -0.0508544973794026,
                            0.03923165829558719, -0.01917688711906226)


@inline_rig_kernel
def wrap(angle: float) -> float:
    """Wrap to (-pi, pi]: pi stays pi and -pi becomes pi. Checked for angles
    up to 1e6 rad in size (400,000 random ones), and ulp by ulp around the
    multiples of pi up to 400 pi (``tests/test_kinematics.py``); the rigs'
    angles stay within a few turns. Far past that, rounding loses the count
    of turns."""
    shifted = math.pi - angle
    wrapped = math.pi - (shifted - TWO_PI * math.floor(shifted * _INV_TWO_PI))
    # Rounding can land a few ulps outside (angles near an odd multiple of
    # pi, or hundreds of radians): fold those back in.
    wrapped = wrapped - TWO_PI if wrapped > math.pi else wrapped
    return math.pi if wrapped <= -math.pi else wrapped


@inline_rig_kernel
def arctan2(y: float, x: float) -> float:
    """The angle of (x, y) in [-pi, pi], as ``math.atan2`` gives it, by
    arithmetic alone, so that a loop over lanes of it vectorizes (the C
    library's is a call, taken one lane at a time). For finite x and y
    below about 1e307 in size (beyond, ``low + high`` overflows; two
    infinities give NaN, not a multiple of pi/4): the rig's readings are
    far inside. Within 2 ulp of the C
    library's at 400,000 random points of two spreads of scale, and at the
    axes, the diagonals and the reduction's seams, with its signs of zero and
    of pi
    (``tests/test_kinematics.py``); NaN in gives NaN. The reduction: to the
    first octant by |y| <= |x| (swapping gives pi/2 - angle), then past
    tan(pi/8) by atan(a) = pi/4 + atan((a - 1) / (a + 1)), both in one
    division, then the polynomial."""
    ay, ax = abs(y), abs(x)
    swap = ay > ax
    low = ax if swap else ay
    high = ay if swap else ax
    far = low > _TAN_PI_8 * high
    num = low - high if far else low
    den = low + high if far else high
    t = num / (1.0 if den == 0.0 else den)  # (0, 0): 0, as atan2
    s = t * t
    p = _A10
    p = p * s + _A9
    p = p * s + _A8
    p = p * s + _A7
    p = p * s + _A6
    p = p * s + _A5
    p = p * s + _A4
    p = p * s + _A3
    p = p * s + _A2
    p = p * s + _A1
    p = p * s + _A0
    angle = t + t * (s * p)
    angle = (angle + _QUARTER_PI_REST) + _QUARTER_PI if far else angle
    angle = (_HALF_PI_REST - angle) + _HALF_PI if swap else angle
    # (x = -0.0 with y != 0 is on the y axis: pi/2 exactly, not pi - pi/2)
    behind = (math.copysign(1.0, x) < 0.0) & ((ax != 0.0) | (ay == 0.0))  # (no branch: & and |)
    angle = (_PI_REST - angle) + math.pi if behind else angle
    return math.copysign(angle, y)


@rig_kernel
def steering_geometry(
    steering_angle: float, speed: float, period: float, wheelbase: float, trailer_length: float, substeps: int
) -> tuple[float, float, float, float, float, float, float, float]:
    """The exact maps of one sub-period at a steering angle:

    (dth0, chord, cos(dth0 / 2), sin(dth0 / 2), e11, e12, e21, e22): the
    truck's heading change dth0 = v tan(phi) h / L0, the chord of its arc
    2 r sin(dth0 / 2) = v h sinc(dth0 / 2) (which holds as dth0 -> 0), the
    half-turn rotation the chord points along, and the hitch's matrix
    exp(h M) = c I + s M, where M^2 = d I, d = (b^2 - a^2) / 4, and
    (c, s) = (cos(k h), sin(k h) / k) for d = -k^2 < 0,
    (cosh(k h), sinh(k h) / k) for d = k^2 > 0 and (1, h) for d = 0.
    """
    h = period / substeps
    a = speed * math.tan(steering_angle) / wheelbase
    b = speed / trailer_length
    dth0 = a * h
    half = 0.5 * dth0
    chord = speed * h if half == 0.0 else speed * h * math.sin(half) / half
    d = 0.25 * (b * b - a * a)
    if d < 0.0:
        k = math.sqrt(-d)
        c, s = math.cos(k * h), math.sin(k * h) / k
    elif d > 0.0:
        k = math.sqrt(d)
        c, s = math.cosh(k * h), math.sinh(k * h) / k
    else:
        c, s = 1.0, h
    return (dth0, chord, math.cos(half), math.sin(half),
            c - 0.5 * b * s, 0.5 * a * s, -0.5 * a * s, c + 0.5 * b * s)


@inline_rig_kernel
def sub_period(
    x: float, y: float, th0: float, c0: float, s0: float, q1: float, q2: float,
    geometry: tuple[float, float, float, float, float, float, float, float],
) -> tuple[float, float, float, float, float, float, float]:
    """The state vector's entries after one sub-period of the map
    ``geometry`` (:func:`steering_geometry`)."""
    dth0, chord, cos_half, sin_half, e11, e12, e21, e22 = geometry
    c_mid = c0 * cos_half - s0 * sin_half
    s_mid = s0 * cos_half + c0 * sin_half
    x += chord * c_mid
    y += chord * s_mid
    th0 += dth0
    c0 = c_mid * cos_half - s_mid * sin_half
    s0 = s_mid * cos_half + c_mid * sin_half
    q1, q2 = e11 * q1 + e12 * q2, e21 * q1 + e22 * q2
    scale = 1.0 / math.sqrt(q1 * q1 + q2 * q2)
    return x, y, th0, c0, s0, q1 * scale, q2 * scale


@rig_kernel
def advance(
    state: np.ndarray, geometry: tuple[float, float, float, float, float, float, float, float], substeps: int
) -> None:
    """Move ``state`` in place through one control period, steering held at
    the angle whose :func:`steering_geometry` is ``geometry``."""
    x, y, th0, c0, s0, q1, q2 = state[0], state[1], state[2], state[3], state[4], state[5], state[6]
    for _ in range(substeps):
        x, y, th0, c0, s0, q1, q2 = sub_period(x, y, th0, c0, s0, q1, q2, geometry)
    state[0], state[1], state[2], state[3], state[4], state[5], state[6] = x, y, th0, c0, s0, q1, q2


@rig_kernel
def drive(
    state: np.ndarray,
    steering_angle: float,
    speed: float,
    period: float,
    wheelbase: float,
    trailer_length: float,
    substeps: int,
) -> None:
    """One control period at ``steering_angle``: :func:`steering_geometry`
    then :func:`advance`."""
    advance(state, steering_geometry(steering_angle, speed, period, wheelbase, trailer_length, substeps), substeps)


@inline_rig_kernel
def hitch_of(q1: float, q2: float) -> float:
    """The hitch angle psi = th0 - th1 from (sin(psi / 2), cos(psi / 2)),
    wrapped to (-pi, pi]."""
    return wrap(2.0 * arctan2(q1, q2))


@rig_kernel
def hitch(state: np.ndarray) -> float:
    """The hitch angle psi = th0 - th1 of a state, wrapped to (-pi, pi]."""
    return hitch_of(state[5], state[6])


@inline_rig_kernel
def trailer_heading_of(c0: float, s0: float, q1: float, q2: float) -> tuple[float, float]:
    """cos and sin of the trailer heading th1 = th0 - psi, from cos th0,
    sin th0 and the double-angle forms of cos psi, sin psi."""
    c_psi, s_psi = q2 * q2 - q1 * q1, 2.0 * q1 * q2
    return c0 * c_psi + s0 * s_psi, s0 * c_psi - c0 * s_psi


@rig_kernel
def trailer_heading(state: np.ndarray) -> tuple[float, float]:
    """cos and sin of a state's trailer heading (:func:`trailer_heading_of`)."""
    return trailer_heading_of(state[3], state[4], state[5], state[6])


@rig_kernel
def trailer_point(state: np.ndarray, trailer_length: float) -> tuple[float, float]:
    """The trailer reference point: the trailer axle midpoint."""
    c1, s1 = trailer_heading(state)
    return state[0] - trailer_length * c1, state[1] - trailer_length * s1


@rig_kernel
def pose(state: np.ndarray, trailer_length: float) -> tuple[float, float, float, float, float, float]:
    """The ground truth of a state in one call: hitch point (x, y), truck
    heading th0, trailer heading th1 = th0 - psi (both unwrapped) and the
    trailer reference point."""
    rx, ry = trailer_point(state, trailer_length)
    return state[0], state[1], state[2], state[2] - hitch(state), rx, ry


@inline_rig_kernel
def readings(
    x: float, y: float, c0: float, s0: float, q1: float, q2: float,
    goal_x: float, goal_y: float, trailer_length: float,
) -> tuple[float, float, float]:
    """True (hitch_angle, goal_angle, goal_distance) of the state vector's
    entries (its th0 is not needed).

    The goal angle is the bearing of the goal from the trailer reference
    point, measured from the trailer's backing direction (th1 + pi): the
    angle from (-cos th1, -sin th1) to the goal, by one arctangent of its
    cross and dot products, in (-pi, pi]."""
    c1, s1 = trailer_heading_of(c0, s0, q1, q2)
    dx = goal_x - (x - trailer_length * c1)
    dy = goal_y - (y - trailer_length * s1)
    goal_angle = arctan2(s1 * dx - c1 * dy, -(c1 * dx + s1 * dy))
    goal_angle = math.pi if goal_angle == -math.pi else goal_angle  # a -0.0 cross product: keep (-pi, pi]
    return hitch_of(q1, q2), goal_angle, math.sqrt(dx * dx + dy * dy)


@rig_kernel
def sense(
    state: np.ndarray, goal_x: float, goal_y: float, trailer_length: float
) -> tuple[float, float, float]:
    """True (hitch_angle, goal_angle, goal_distance) of a state (:func:`readings`)."""
    return readings(state[0], state[1], state[3], state[4], state[5], state[6], goal_x, goal_y, trailer_length)


@inline_rig_kernel
def steered(
    left_turn: bool,
    left: tuple[float, float, float, float, float, float, float, float],
    right: tuple[float, float, float, float, float, float, float, float],
) -> tuple[float, float, float, float, float, float, float, float]:
    """``left`` where ``left_turn``, else ``right``, entry by entry (a
    choice of numbers, which vectorizes, not of tuples)."""
    return (left[0] if left_turn else right[0], left[1] if left_turn else right[1],
            left[2] if left_turn else right[2], left[3] if left_turn else right[3],
            left[4] if left_turn else right[4], left[5] if left_turn else right[5],
            left[6] if left_turn else right[6], left[7] if left_turn else right[7])


@rig_kernel
def step_lanes(
    lanes: np.ndarray,
    steering: np.ndarray,
    count: int,
    left: tuple[float, float, float, float, float, float, float, float],
    right: tuple[float, float, float, float, float, float, float, float],
    substeps: int,
    goals: np.ndarray,
    trailer_length: float,
    sensed: np.ndarray,
) -> None:
    """One control period of the first ``count`` rigs of many at once, then
    their readings.

    Lane i's state vector is the column ``lanes[:, i]`` (shape
    (STATE_SIZE, n)); it steers by the map ``left`` where ``steering[i] >
    0`` and ``right`` elsewhere (bang-bang: :func:`steering_geometry` of
    +angle and -angle), with its goal at ``goals[:, i]`` (x, y), and its
    (hitch_angle, goal_angle, goal_distance) go to ``sensed[:, i]``: what
    :func:`advance` then :func:`sense` give, bit for bit."""
    for _ in range(substeps - 1):
        for i in range(count):
            _lane_sub_period(lanes, i, steering[i] > 0.0, left, right)
    for i in range(count):
        x, y, _, c0, s0, q1, q2 = _lane_sub_period(lanes, i, steering[i] > 0.0, left, right)
        sensed[0, i], sensed[1, i], sensed[2, i] = readings(x, y, c0, s0, q1, q2, goals[0, i], goals[1, i],
                                                            trailer_length)


@inline_rig_kernel
def set_lane(lanes: np.ndarray, i: int, entries: tuple[float, float, float, float, float, float, float]) -> None:
    """Put a state vector's entries in lane i, the column ``lanes[:, i]``."""
    x, y, th0, c0, s0, q1, q2 = entries
    lanes[0, i], lanes[1, i], lanes[2, i], lanes[3, i] = x, y, th0, c0
    lanes[4, i], lanes[5, i], lanes[6, i] = s0, q1, q2


@inline_rig_kernel
def _lane_sub_period(
    lanes: np.ndarray,
    i: int,
    left_turn: bool,
    left: tuple[float, float, float, float, float, float, float, float],
    right: tuple[float, float, float, float, float, float, float, float],
) -> tuple[float, float, float, float, float, float, float]:
    """Move lane i through one sub-period; return its new entries."""
    entries = sub_period(lanes[0, i], lanes[1, i], lanes[2, i], lanes[3, i], lanes[4, i], lanes[5, i],
                         lanes[6, i], steered(left_turn, left, right))
    set_lane(lanes, i, entries)
    return entries


@inline_rig_kernel
def pose_state(
    x: float, y: float, th0: float, hitch_angle: float
) -> tuple[float, float, float, float, float, float, float]:
    """The state vector's entries of a pose: hitch point (x, y), truck
    heading, hitch angle."""
    return x, y, th0, math.cos(th0), math.sin(th0), math.sin(0.5 * hitch_angle), math.cos(0.5 * hitch_angle)


@rig_kernel
def set_pose(state: np.ndarray, x: float, y: float, th0: float, hitch_angle: float) -> None:
    """Fill ``state`` from a pose: hitch point (x, y), truck heading, hitch angle."""
    state[0], state[1], state[2], state[3], state[4], state[5], state[6] = pose_state(x, y, th0, hitch_angle)


@inline_rig_kernel
def placement(
    hitch_angle: float, goal_angle: float, start_distance: float, trailer_length: float
) -> tuple[tuple[float, float, float, float, float, float, float], float, float]:
    """A trial's start: the state vector's entries with the trailer reference
    point at the origin, trailer heading 0 (so it backs toward -x) and the
    truck at the given hitch angle, and the goal placed ``start_distance``
    away at the given goal angle."""
    direction = math.pi + goal_angle
    return (pose_state(trailer_length, 0.0, hitch_angle, hitch_angle),
            start_distance * math.cos(direction), start_distance * math.sin(direction))


@rig_kernel
def place(
    state: np.ndarray,
    hitch_angle: float,
    goal_angle: float,
    start_distance: float,
    trailer_length: float,
) -> tuple[float, float]:
    """Set up a trial in ``state`` (:func:`placement`) and return the goal."""
    entries, goal_x, goal_y = placement(hitch_angle, goal_angle, start_distance, trailer_length)
    state[0], state[1], state[2], state[3], state[4], state[5], state[6] = entries
    return goal_x, goal_y
