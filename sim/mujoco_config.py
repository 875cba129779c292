"""Configuration of the MuJoCo rig: the ``[mujoco]`` and ``[mujoco.noise]`` tables.

Kept apart from ``sim.mujoco_rig`` so that loading a config never imports
MuJoCo. Example TOML::

    [mujoco]
    slew_rate_deg_s = 600.0   # or inf: ideal, instant steering
    timestep = 0.005

    [mujoco.noise]
    enabled = false           # readings equal the ground truth
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


MAX_NOISE_DEG = 360.0
"""The largest noise std and sensor range (degrees): a full turn."""
MIN_RANGE_DEG = 1e-6
"""The smallest sensor range (degrees)."""


@dataclass
class NoiseConfig:
    """The seeded sensor noise model (``sim.sensor_noise``). MuJoCo stores a
    sensor's ``noise`` attribute but never applies it, so the rig does."""

    enabled: bool = True
    """False: readings equal the ground truth, whatever the values below."""
    hitch_std_deg: float = 0.5
    """Gaussian noise on the hitch-angle reading (std, degrees)."""
    goal_std_deg: float = 1.0
    """Gaussian noise on the goal-angle reading (std, degrees)."""
    bits: int = 10
    """Quantization of each reading, like a potentiometer read by an ADC of
    this many bits over the sensor's range; 0 turns quantization off."""
    hitch_range_deg: float = 120.0
    """The hitch sensor spans +-this (the hitch's mechanical stop)."""
    goal_range_deg: float = 180.0
    """The goal sensor spans +-this."""
    latency_periods: int = 0
    """Each reading is this many control periods old."""
    seed: int = 0
    """Seed of the noise generator (one stream per rig; a run's rig mixes in
    the run's own seed, :class:`sim.sensor_noise.SensorNoise`)."""


@dataclass
class MujocoConfig:
    """Physics and actuators of the MuJoCo rig (SI units unless named)."""

    model: str = ""
    """Path of an MJCF file; empty: the packaged ``sim.models/truck_trailer.xml``.
    A relative path is taken from the current directory, not the config
    file's: runs record it as written, with the file's SHA-256."""
    timestep: float = 0.005
    """Physics timestep, seconds; the control period must be a whole number of them."""
    slew_rate_deg_s: float = 400.0
    """Steering servo slew rate, deg/s (a hobby servo: 0.15 s per 60 deg);
    ``inf`` moves the setpoint instantly (ideal steering)."""
    settle_time: float = 0.1
    """Seconds the rig rests on its wheels at reset, before it is placed
    exactly, so the contacts are loaded when the trial starts."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)


MIN_TIMESTEP = 1e-6
"""The shortest physics timestep, s (50,000 physics steps per default control period)."""
MIN_SLEW_RATE = 1.0
"""The slowest steering servo, deg/s (a full 90 deg sweep in a minute and a half)."""
MAX_SETTLE_TIME = 60.0
"""The longest settle at a reset, s."""
MAX_LATENCY_PERIODS = 1000
"""The longest sensor latency, control periods (50 s at the default period)."""


def problems(config: MujocoConfig) -> list[str]:
    """What is wrong with ``config``, one message per problem (none: empty)."""
    out = []
    if not (MIN_TIMESTEP <= config.timestep and math.isfinite(config.timestep)):
        out.append(f"mujoco.timestep must be at least {MIN_TIMESTEP:g} s and finite, got {config.timestep}")
    if not config.slew_rate_deg_s >= MIN_SLEW_RATE:
        out.append(f"mujoco.slew_rate_deg_s must be at least {MIN_SLEW_RATE:g}, got {config.slew_rate_deg_s}")
    if not 0 <= config.settle_time <= MAX_SETTLE_TIME:
        out.append(f"mujoco.settle_time must be in [0, {MAX_SETTLE_TIME:g}] s, got {config.settle_time}")
    n = config.noise
    # Past these, a reading is noise alone, and the arithmetic of the noise
    # overflows (a std of 1e308) or an ADC bin has no width (a range of 5e-324).
    for name in ("hitch_std_deg", "goal_std_deg"):
        value = getattr(n, name)
        if not 0 <= value <= MAX_NOISE_DEG:
            out.append(f"mujoco.noise.{name} must be a non-negative number, at most {MAX_NOISE_DEG:g}, got {value}")
    if not 0 <= n.bits <= 24:
        out.append(f"mujoco.noise.bits must be in [0, 24], got {n.bits}")
    for name in ("hitch_range_deg", "goal_range_deg"):
        if not MIN_RANGE_DEG <= getattr(n, name) <= MAX_NOISE_DEG:
            out.append(f"mujoco.noise.{name} must be in [{MIN_RANGE_DEG:g}, {MAX_NOISE_DEG:g}] (positive and finite), "
                       f"got {getattr(n, name)}")
    if not 0 <= n.latency_periods <= MAX_LATENCY_PERIODS:
        out.append(f"mujoco.noise.latency_periods must be in [0, {MAX_LATENCY_PERIODS}], got {n.latency_periods}")
    if not 0 <= n.seed < 2**32:  # one 32-bit word: a run's seed follows it in the generator's seed
        out.append(f"mujoco.noise.seed must be in [0, {2**32 - 1}], got {n.seed}")
    return out
