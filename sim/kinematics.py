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
  have a closed form), and
* the trailer heading is integrated with classical RK4 against that exact
  th0(t), in ``substeps`` equal sub-periods.

With one substep at the spec's 0.05 s and 5 in/s, the position error after
1000 steps of bang-bang steering is below 1e-6 in against 256 substeps (see
``tests/test_kinematics.py``, which asserts it).
"""

from __future__ import annotations

import math

import numpy as np
from sim.jit import kernel

TWO_PI = 2.0 * math.pi


@kernel
def wrap(angle: float) -> float:
    """Wrap to (-pi, pi]: pi stays pi and -pi becomes pi."""
    shifted = math.pi - angle
    return math.pi - (shifted - TWO_PI * math.floor(shifted / TWO_PI))


@kernel
def advance(
    state: np.ndarray,
    steering_angle: float,
    speed: float,
    period: float,
    wheelbase: float,
    trailer_length: float,
    substeps: int,
) -> None:
    """Move ``state`` in place through one control period."""
    h = period / substeps
    turn_rate = speed * math.tan(steering_angle) / wheelbase
    trailer_rate = speed / trailer_length
    x, y, th0, th1 = state[0], state[1], state[2], state[3]
    for _ in range(substeps):
        dth0 = turn_rate * h
        th0_mid = th0 + 0.5 * dth0
        th0_end = th0 + dth0
        if abs(dth0) > 1e-9:
            radius = speed / turn_rate
            x += radius * (math.sin(th0_end) - math.sin(th0))
            y -= radius * (math.cos(th0_end) - math.cos(th0))
        else:
            # Straight to within rounding: the chord of a vanishing arc.
            x += speed * h * math.cos(th0_mid)
            y += speed * h * math.sin(th0_mid)
        k1 = trailer_rate * math.sin(th0 - th1)
        k2 = trailer_rate * math.sin(th0_mid - (th1 + 0.5 * h * k1))
        k3 = trailer_rate * math.sin(th0_mid - (th1 + 0.5 * h * k2))
        k4 = trailer_rate * math.sin(th0_end - (th1 + h * k3))
        th1 += h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
        th0 = th0_end
    state[0], state[1], state[2], state[3] = x, y, th0, th1


@kernel
def trailer_point(state: np.ndarray, trailer_length: float) -> tuple[float, float]:
    """The trailer reference point: the trailer axle midpoint."""
    return (
        state[0] - trailer_length * math.cos(state[3]),
        state[1] - trailer_length * math.sin(state[3]),
    )


@kernel
def sense(
    state: np.ndarray, goal_x: float, goal_y: float, trailer_length: float
) -> tuple[float, float, float]:
    """True (hitch_angle, goal_angle, goal_distance) of a state."""
    rx, ry = trailer_point(state, trailer_length)
    hitch_angle = wrap(state[2] - state[3])
    bearing = math.atan2(goal_y - ry, goal_x - rx)
    goal_angle = wrap(bearing - state[3] - math.pi)
    return hitch_angle, goal_angle, math.hypot(goal_x - rx, goal_y - ry)


@kernel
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
