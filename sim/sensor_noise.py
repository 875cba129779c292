"""The seeded sensor noise model of the MuJoCo rig.

MuJoCo (since 3.1.4) stores a sensor's ``noise`` attribute but never applies
it, so the rig corrupts the true readings itself, in the order a physical
sensor chain would:

1. **latency**: the reading reported now was taken ``latency_periods``
   control periods ago (at the start of a trial, the first reading repeats);
2. **Gaussian noise**: independent, zero mean, one std per sensor;
3. **quantization**: like a potentiometer over +-range read by a ``bits``-bit
   ADC: the value is clipped to the range and replaced by the centre of its
   ADC bin.

The goal angle is wrapped to (-pi, pi] after the noise. With the model
disabled the readings are returned unchanged, bit for bit.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from icarl.robot import wrap_angle
from sim.mujoco_config import NoiseConfig


def quantize(value: float, span: float, bits: int) -> float:
    """The centre of the ``bits``-bit ADC bin of ``value`` over [-span, span]."""
    levels = 1 << bits
    width = 2.0 * span / levels
    code = min(max(math.floor((value + span) / width), 0), levels - 1)
    return -span + (code + 0.5) * width


class SensorNoise:
    """Corrupts (hitch_angle, goal_angle) readings; radians in and out."""

    def __init__(self, config: NoiseConfig, run_seed: int | None = None) -> None:
        """The generator is seeded from ``config.seed`` and, for the rig of
        a run, that run's seed: runs of other seeds draw independent noise,
        as runs on a physical robot would. (numpy's ``SeedSequence`` takes
        [s, 0] as s, so a run of seed 0 draws what a rig of no run does.)"""
        self.config = config
        self.rng = np.random.default_rng(config.seed if run_seed is None else [config.seed, run_seed])
        self._history: collections.deque[tuple[float, float]] = collections.deque(
            maxlen=config.latency_periods + 1
        )

    @property
    def active(self) -> bool:
        return self.config.enabled

    def reset(self) -> None:
        """Start a trial: forget the readings of the last one (the generator
        runs on, so trials draw different noise)."""
        self._history.clear()

    def read(self, hitch_angle: float, goal_angle: float) -> tuple[float, float]:
        """The reported readings for the true ``hitch_angle`` and ``goal_angle``."""
        if not self.config.enabled:
            return hitch_angle, goal_angle
        c = self.config
        if not self._history:
            self._history.extend([(hitch_angle, goal_angle)] * (c.latency_periods + 1))
        else:
            self._history.append((hitch_angle, goal_angle))
        hitch, goal = self._history[0]
        noise = self.rng.standard_normal(2)
        hitch += math.radians(c.hitch_std_deg) * noise[0]
        goal = wrap_angle(goal + math.radians(c.goal_std_deg) * noise[1])
        if c.bits > 0:
            hitch = quantize(hitch, math.radians(c.hitch_range_deg), c.bits)
            goal = quantize(goal, math.radians(c.goal_range_deg), c.bits)
        return hitch, goal
