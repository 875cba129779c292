"""Top-down outlines of a rig's ground-truth pose, for drawing.

Both views of a trial, the Rerun recording (``icarl.recording``) and the
video (``icarl.render``), draw the truck and trailer as the same rectangles,
computed here from :class:`icarl.robot.Pose` values alone, so every rig draws
alike. Lengths in inches, headings in radians (x forward, y left).

* Truck: a rectangle ``truck_width`` wide from ``overhang`` behind the rear
  axle (the hitch point) to ``overhang`` in front of the front axle, which is
  ``wheelbase`` ahead of the rear axle along the truck heading.
* Trailer: a rectangle ``trailer_width`` wide from ``overhang`` behind the
  trailer reference point (the axle midpoint) to ``tongue`` short of the
  hitch point, along the trailer heading. Its length comes from the pose (the
  hitch-to-reference distance), so it needs no rig constant.

The widths and overhangs only shape the drawing; no equation of the task uses
them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icarl.robot import Pose

POSE_FIELDS: tuple[str, ...] = Pose._fields
"""Column order of a pose array: the fields of :class:`Pose`."""


@dataclass(frozen=True)
class BodyGeometry:
    """Drawing dimensions, inches. ``wheelbase`` is the rig's L0."""

    wheelbase: float = 7.0
    truck_width: float = 5.0
    trailer_width: float = 6.0
    overhang: float = 1.5
    tongue: float = 3.0


def _rectangles(x: np.ndarray, y: np.ndarray, heading: np.ndarray, back: np.ndarray, front: np.ndarray,
                width: float) -> np.ndarray:
    """Closed rectangles (n, 5, 2) along ``heading`` from ``back`` behind
    (x, y) to ``front`` ahead of it."""
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    along = np.stack([-back, front, front, -back, -back], axis=1)  # (n, 5)
    across = np.array([-1.0, -1.0, 1.0, 1.0, -1.0]) * (width / 2.0)  # (5,)
    px = x[:, None] + along * c - across * s
    py = y[:, None] + along * s + across * c
    return np.stack([px, py], axis=-1)


def outlines(poses: np.ndarray, geometry: BodyGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Truck and trailer outlines of each row of ``poses`` (n, 8), as closed
    polygons (n, 5, 2) each."""
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    col = {name: poses[:, i] for i, name in enumerate(POSE_FIELDS)}
    n = poses.shape[0]
    truck = _rectangles(col["truck_x"], col["truck_y"], col["truck_heading"],
                        np.full(n, geometry.overhang), np.full(n, geometry.wheelbase + geometry.overhang),
                        geometry.truck_width)
    length = np.hypot(col["truck_x"] - col["trailer_x"], col["truck_y"] - col["trailer_y"])
    trailer = _rectangles(col["trailer_x"], col["trailer_y"], col["trailer_heading"],
                          np.full(n, geometry.overhang), length - geometry.tongue, geometry.trailer_width)
    return truck, trailer


def circle(x: float, y: float, radius: float, points: int = 48) -> np.ndarray:
    """A closed polygon (points + 1, 2) approximating a circle."""
    a = np.linspace(0.0, 2.0 * np.pi, points + 1)
    return np.stack([x + radius * np.cos(a), y + radius * np.sin(a)], axis=-1)
