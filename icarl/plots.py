"""Figures, drawn headless with matplotlib's Agg backend."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from icarl.io import atomic_path  # noqa: E402
from icarl.metrics import rolling_rate  # noqa: E402


def learning_curve(
    path: str | Path, successes: np.ndarray, lengths: np.ndarray, title: str, window: int = 25
) -> None:
    """Rolling success rate and trial length per trial, written atomically."""
    trials = np.arange(1, len(successes) + 1)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    top.plot(trials, rolling_rate(successes, window), color="tab:blue")
    top.set_ylabel(f"success rate\n(trailing {window} trials)")
    top.set_ylim(-0.02, 1.02)
    top.grid(alpha=0.3)
    top.set_title(title)
    bottom.plot(trials, lengths, ".", markersize=2, color="tab:gray")
    bottom.set_ylabel("trial length (steps)")
    bottom.set_xlabel("trial")
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
