"""Run statistics named as in the spec."""

from __future__ import annotations

from typing import Iterable

import numpy as np

from icarl.robot import Outcome

ULTIMATE_WINDOW = 50
"""The ultimate success rate is the success rate over a run's last 50 trials."""


def completed_successes(outcomes: Iterable[Outcome | int]) -> np.ndarray:
    """1 for a success and 0 for a failure, per completed trial in order, of
    :class:`Outcome` members or their integer codes (``icarl.fast.run_fast``'s
    outcome array). Aborted trials (a serial fault, a physics error) are left
    out: they were never judged, and the learner was not updated from them."""
    codes = [o if isinstance(o, Outcome) else Outcome(o) for o in outcomes]
    return np.array([o is Outcome.SUCCESS for o in codes if o is not Outcome.ABORTED], dtype=int)


def ultimate_success_rate(successes: np.ndarray, window: int = ULTIMATE_WINDOW) -> float:
    """Success rate over the last ``window`` trials (all of them if fewer)."""
    successes = np.asarray(successes, dtype=float)
    if successes.size == 0:
        return float("nan")
    return float(successes[-window:].mean())


def rolling_rate(successes: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over up to ``window`` trials, one value per trial."""
    successes = np.asarray(successes, dtype=float)
    cum = np.concatenate([[0.0], np.cumsum(successes)])
    idx = np.arange(1, successes.size + 1)
    lo = np.maximum(idx - window, 0)
    return (cum[idx] - cum[lo]) / (idx - lo)
