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
once per run (:func:`steering_geometry`) and then each period is two fixed
rotations of (cos th0, sin th0) and one fixed 2 x 2 product for q, with no
trigonometric call (the step-by-step rig, :func:`drive`, recomputes the map
of its steering angle every period); sensing (:func:`sense`) takes two
arctangents and a square root. ``substeps`` splits a period into equal
sub-periods of the same exact maps, which changes only the rounding:
``tests/test_kinematics.py`` asserts that one and 256 sub-periods agree
within 1e-8 in and 1e-9 rad after 1000 bang-bang periods, and checks the
maps against fine RK4 on the equations above within 1e-10.

State vector (:data:`STATE_SIZE` entries)::

    [x, y, th0, cos th0, sin th0, sin(psi / 2), cos(psi / 2)]

The carried cosines and sines follow th0 by rotation and drift from it by
rounding only; q is rescaled to unit length every sub-period.
"""

from __future__ import annotations

import math

import numpy as np
from sim.jit import step_kernel

STATE_SIZE = 7
"""Entries of the state vector (see the module docstring)."""
TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / TWO_PI


@step_kernel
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
    if wrapped > math.pi:
        wrapped -= TWO_PI
    if wrapped <= -math.pi:
        wrapped = math.pi
    return wrapped


@step_kernel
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


@step_kernel
def advance(
    state: np.ndarray, geometry: tuple[float, float, float, float, float, float, float, float], substeps: int
) -> None:
    """Move ``state`` in place through one control period, steering held at
    the angle whose :func:`steering_geometry` is ``geometry``."""
    dth0, chord, cos_half, sin_half, e11, e12, e21, e22 = geometry
    x, y, th0, c0, s0, q1, q2 = state[0], state[1], state[2], state[3], state[4], state[5], state[6]
    for _ in range(substeps):
        c_mid = c0 * cos_half - s0 * sin_half
        s_mid = s0 * cos_half + c0 * sin_half
        x += chord * c_mid
        y += chord * s_mid
        th0 += dth0
        c0 = c_mid * cos_half - s_mid * sin_half
        s0 = s_mid * cos_half + c_mid * sin_half
        q1, q2 = e11 * q1 + e12 * q2, e21 * q1 + e22 * q2
        scale = 1.0 / math.sqrt(q1 * q1 + q2 * q2)
        q1 *= scale
        q2 *= scale
    state[0], state[1], state[2], state[3], state[4], state[5], state[6] = x, y, th0, c0, s0, q1, q2


@step_kernel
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


@step_kernel
def hitch(state: np.ndarray) -> float:
    """The hitch angle psi = th0 - th1, wrapped to (-pi, pi]."""
    return wrap(2.0 * math.atan2(state[5], state[6]))


@step_kernel
def trailer_heading(state: np.ndarray) -> tuple[float, float]:
    """cos and sin of the trailer heading th1 = th0 - psi, from the carried
    cos th0, sin th0 and the double-angle forms of cos psi, sin psi."""
    c0, s0, q1, q2 = state[3], state[4], state[5], state[6]
    c_psi, s_psi = q2 * q2 - q1 * q1, 2.0 * q1 * q2
    return c0 * c_psi + s0 * s_psi, s0 * c_psi - c0 * s_psi


@step_kernel
def trailer_point(state: np.ndarray, trailer_length: float) -> tuple[float, float]:
    """The trailer reference point: the trailer axle midpoint."""
    c1, s1 = trailer_heading(state)
    return state[0] - trailer_length * c1, state[1] - trailer_length * s1


@step_kernel
def pose(state: np.ndarray, trailer_length: float) -> tuple[float, float, float, float, float, float]:
    """The ground truth of a state in one call: hitch point (x, y), truck
    heading th0, trailer heading th1 = th0 - psi (both unwrapped) and the
    trailer reference point."""
    rx, ry = trailer_point(state, trailer_length)
    return state[0], state[1], state[2], state[2] - hitch(state), rx, ry


@step_kernel
def sense(
    state: np.ndarray, goal_x: float, goal_y: float, trailer_length: float
) -> tuple[float, float, float]:
    """True (hitch_angle, goal_angle, goal_distance) of a state.

    The goal angle is the bearing of the goal from the trailer reference
    point, measured from the trailer's backing direction (th1 + pi): the
    angle from (-cos th1, -sin th1) to the goal, by one arctangent of its
    cross and dot products, in (-pi, pi]."""
    c1, s1 = trailer_heading(state)
    dx = goal_x - (state[0] - trailer_length * c1)
    dy = goal_y - (state[1] - trailer_length * s1)
    goal_angle = math.atan2(s1 * dx - c1 * dy, -(c1 * dx + s1 * dy))
    if goal_angle == -math.pi:  # atan2's -0.0 side: keep wrap's (-pi, pi]
        goal_angle = math.pi
    return hitch(state), goal_angle, math.sqrt(dx * dx + dy * dy)


@step_kernel
def set_pose(state: np.ndarray, x: float, y: float, th0: float, hitch_angle: float) -> None:
    """Fill ``state`` from a pose: hitch point (x, y), truck heading, hitch angle."""
    state[0], state[1], state[2] = x, y, th0
    state[3], state[4] = math.cos(th0), math.sin(th0)
    state[5], state[6] = math.sin(0.5 * hitch_angle), math.cos(0.5 * hitch_angle)


@step_kernel
def place(
    state: np.ndarray,
    hitch_angle: float,
    goal_angle: float,
    start_distance: float,
    trailer_length: float,
) -> tuple[float, float]:
    """Set up a trial: trailer reference point at the origin, trailer heading
    0 (so it backs toward -x), truck at the given hitch angle, and return the
    goal placed ``start_distance`` away at the given goal angle."""
    set_pose(state, trailer_length, 0.0, hitch_angle, hitch_angle)
    direction = math.pi + goal_angle
    return start_distance * math.cos(direction), start_distance * math.sin(direction)
