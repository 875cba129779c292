"""Compiled kinematics of the on-axle truck and trailer (spec section 1).

These kernels are the single implementation of the rig equations. The
step-by-step :class:`sim.kinematic.KinematicRig` calls them one period at a
time from Python; the fast experiment path (``icarl.fast``) calls the same
functions inside one compiled loop.

State vector ``state = [x, y, th0, th1]``: truck rear-axle midpoint (which is
also the hitch point), truck heading, trailer heading. Inches and radians.

    dx/dt   = v cos(th0)
    dy/dt   = v sin(th0)
    dth0/dt = (v / L0) tan(phi)
    dth1/dt = (v / L1) sin(th0 - th1)

Integration per control period, with phi held constant over the period:

* the truck moves on an exact circular arc (th0 is linear in time, so x and y
  have a closed form: :func:`steering_geometry`), and
* the hitch angle psi = th0 - th1 then obeys an autonomous equation,
  dpsi/dt = v tan(phi) / L0 - (v / L1) sin(psi), summed as a Taylor series
  to order 6 (:func:`hitch_increment`), in ``substeps`` equal sub-periods.

With one substep at the spec's 0.05 s and 5 in/s, the trailer reference
point's error after 1000 steps of bang-bang steering is below 1e-6 in
against 256 substeps (``tests/test_kinematics.py`` asserts it).
"""

from __future__ import annotations

import math

import numpy as np
from sim.jit import step_kernel

TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / TWO_PI
# Reciprocals for the Taylor recurrences: a product is several times cheaper
# than a division on the critical path.
_INV = (0.0, 1.0, 1.0 / 2.0, 1.0 / 3.0, 1.0 / 4.0, 1.0 / 5.0, 1.0 / 6.0)


@step_kernel
def wrap(angle: float) -> float:
    """Wrap to (-pi, pi]: pi stays pi and -pi becomes pi."""
    shifted = math.pi - angle
    return math.pi - (shifted - TWO_PI * math.floor(shifted * _INV_TWO_PI))


@step_kernel
def steering_geometry(
    steering_angle: float, speed: float, period: float, wheelbase: float, substeps: int
) -> tuple[float, float]:
    """The truck's motion in one sub-period at a steering angle: the heading
    change dth0 = v tan(phi) h / L0 and the chord of the arc it drives,
    2 r sin(dth0 / 2) = v h sinc(dth0 / 2) (which holds as dth0 -> 0)."""
    h = period / substeps
    dth0 = speed * math.tan(steering_angle) / wheelbase * h
    half = 0.5 * dth0
    chord = speed * h if half == 0.0 else speed * h * math.sin(half) / half
    return dth0, chord


@step_kernel
def hitch_increment(hitch: float, turn_rate: float, trailer_rate: float, h: float) -> float:
    """Change of the hitch angle psi = th0 - th1 over time ``h``.

    With phi held, psi obeys the autonomous equation
    dpsi/dt = turn_rate - trailer_rate sin(psi); this sums its Taylor series
    to order 6, with the coefficients from the Taylor-mode recurrences of sin
    and cos (s_k = sum_j j p_j c_{k-j} / k, c_k = -sum_j j p_j s_{k-j} / k).
    One sin and one cos per period instead of RK4's four sines.
    """
    a = trailer_rate
    s0, c0 = math.sin(hitch), math.cos(hitch)
    p1 = turn_rate - a * s0
    s1, c1 = p1 * c0, -p1 * s0
    p2 = -a * s1 * _INV[2]
    s2 = (p1 * c1 + 2.0 * p2 * c0) * _INV[2]
    c2 = -(p1 * s1 + 2.0 * p2 * s0) * _INV[2]
    p3 = -a * s2 * _INV[3]
    s3 = (p1 * c2 + 2.0 * p2 * c1 + 3.0 * p3 * c0) * _INV[3]
    c3 = -(p1 * s2 + 2.0 * p2 * s1 + 3.0 * p3 * s0) * _INV[3]
    p4 = -a * s3 * _INV[4]
    s4 = (p1 * c3 + 2.0 * p2 * c2 + 3.0 * p3 * c1 + 4.0 * p4 * c0) * _INV[4]
    c4 = -(p1 * s3 + 2.0 * p2 * s2 + 3.0 * p3 * s1 + 4.0 * p4 * s0) * _INV[4]
    p5 = -a * s4 * _INV[5]
    s5 = (p1 * c4 + 2.0 * p2 * c3 + 3.0 * p3 * c2 + 4.0 * p4 * c1 + 5.0 * p5 * c0) * _INV[5]
    p6 = -a * s5 * _INV[6]
    return h * (p1 + h * (p2 + h * (p3 + h * (p4 + h * (p5 + h * p6)))))


@step_kernel
def advance(
    state: np.ndarray,
    dth0: float,
    chord: float,
    speed: float,
    period: float,
    trailer_length: float,
    substeps: int,
) -> None:
    """Move ``state`` in place through one control period, steering held at
    the angle whose :func:`steering_geometry` is (dth0, chord)."""
    h = period / substeps
    turn_rate = dth0 / h
    trailer_rate = speed / trailer_length
    x, y, th0, th1 = state[0], state[1], state[2], state[3]
    for _ in range(substeps):
        th0_mid = th0 + 0.5 * dth0
        x += chord * math.cos(th0_mid)
        y += chord * math.sin(th0_mid)
        hitch = th0 - th1 + hitch_increment(th0 - th1, turn_rate, trailer_rate, h)
        th0 += dth0
        th1 = th0 - hitch
    state[0], state[1], state[2], state[3] = x, y, th0, th1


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
    dth0, chord = steering_geometry(steering_angle, speed, period, wheelbase, substeps)
    advance(state, dth0, chord, speed, period, trailer_length, substeps)


@step_kernel
def trailer_point(state: np.ndarray, trailer_length: float) -> tuple[float, float]:
    """The trailer reference point: the trailer axle midpoint."""
    return (
        state[0] - trailer_length * math.cos(state[3]),
        state[1] - trailer_length * math.sin(state[3]),
    )


@step_kernel
def sense(
    state: np.ndarray, goal_x: float, goal_y: float, trailer_length: float
) -> tuple[float, float, float]:
    """True (hitch_angle, goal_angle, goal_distance) of a state."""
    rx, ry = trailer_point(state, trailer_length)
    hitch_angle = wrap(state[2] - state[3])
    bearing = math.atan2(goal_y - ry, goal_x - rx)
    goal_angle = wrap(bearing - state[3] - math.pi)
    dx, dy = goal_x - rx, goal_y - ry
    return hitch_angle, goal_angle, math.sqrt(dx * dx + dy * dy)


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
    state[0] = trailer_length
    state[1] = 0.0
    state[2] = hitch_angle
    state[3] = 0.0
    direction = math.pi + goal_angle
    return start_distance * math.cos(direction), start_distance * math.sin(direction)
