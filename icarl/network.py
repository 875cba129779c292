"""Compiled kernels of the learning system (spec section 2).

Each equation of the spec has exactly one implementation here. The
:class:`icarl.learner.Learner` calls them step by step; the fast path
(``icarl.fast``) calls the same functions inside one compiled loop.

Topology: a neuron of a network of side ``size`` has integer coordinates; a
2-D neuron with flat index ``k`` sits at (row, col) = (k // size, k % size).
Distance is Chebyshev (max over dimensions of the coordinate difference) and
the neighborhood of n is every neuron within distance W of it, n included.
"""

from __future__ import annotations

import math

import numpy as np
from sim.jit import inline_step_kernel, kernel, step_kernel


@step_kernel
def chebyshev(a: int, b: int, size: int) -> int:
    """Chebyshev distance between flat indices ``a`` and ``b`` of a size x size grid."""
    return max(abs(a // size - b // size), abs(a % size - b % size))


@step_kernel
def neighborhood_box(center: int, size: int, width: int) -> tuple[int, int, int, int]:
    """N_center = {u : D(center, u) <= width} as the rows r0..r1 and columns
    c0..c1 (inclusive) of the grid that it covers: the Chebyshev ball, clipped
    at the edges, is this box."""
    row, col = center // size, center % size
    return max(row - width, 0), min(row + width, size - 1), max(col - width, 0), min(col + width, size - 1)


@kernel
def neighborhood_2d(center: int, size: int, width: int) -> np.ndarray:
    """Flat indices of N_center = {u : D(center, u) <= width}, ascending."""
    r0, r1, c0, c1 = neighborhood_box(center, size, width)
    out = np.empty((r1 - r0 + 1) * (c1 - c0 + 1), dtype=np.int64)
    n = 0
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            out[n] = r * size + c
            n += 1
    return out


@inline_step_kernel
def select_1d(weights: np.ndarray, x: float) -> int:
    """The neuron whose scalar weight is nearest ``x`` (absolute difference);
    ties go to the lowest coordinate."""
    best = 0
    best_d = abs(weights[0] - x)
    for i in range(1, weights.shape[0]):
        d = abs(weights[i] - x)
        if d < best_d:
            best, best_d = i, d
    return best


@step_kernel
def select_2d(weights: np.ndarray, x0: float, x1: float) -> int:
    """The neuron whose 2-vector weight is nearest (x0, x1) in the Euclidean
    norm; ties go to the lowest coordinate (row first, then column).

    Two running minima, over alternate neurons (0, 1, 3, 5, ... and 2, 4,
    6, ...), merged at the end (the smaller distance, the lower index on a
    tie), and kept with selects
    instead of branches: a branch per neuron mispredicts at every new minimum,
    and one chain of selects waits on itself (``tests/test_network.py``
    checks the result against the first minimum of a plain scan)."""
    n = weights.shape[0]
    a, b = weights[0, 0] - x0, weights[0, 1] - x1
    d0, k0 = a * a + b * b, 0
    d1, k1 = math.inf, 0
    i = 1
    while i + 1 < n:
        a, b = weights[i, 0] - x0, weights[i, 1] - x1
        d = a * a + b * b
        closer = d < d0
        k0 = i if closer else k0
        d0 = d if closer else d0
        a, b = weights[i + 1, 0] - x0, weights[i + 1, 1] - x1
        d = a * a + b * b
        closer = d < d1
        k1 = i + 1 if closer else k1
        d1 = d if closer else d1
        i += 2
    if i < n:
        a, b = weights[i, 0] - x0, weights[i, 1] - x1
        d = a * a + b * b
        closer = d < d0
        k0 = i if closer else k0
        d0 = d if closer else d0
    if d1 < d0 or (d1 == d0 and k1 < k0):
        return k1
    return k0


# The winner cache. Between partition updates direct ICARL's input weights
# stay fixed, so the candidates for nearest neuron of any input in a small
# square of the input space can be listed once and reused: every step then
# scans a few neurons instead of eta^2. The cache is a grid of
# CELLS x CELLS squares over [-1, 1]^2, each built when an input first falls
# in it, and it answers exactly as select_2d does (see select_2d_cached).

CELLS = 16
"""Squares per side of the winner cache's grid over [-1, 1]^2."""
CELL_CAPACITY = 32
"""Candidates a square of the cache holds; a square with more is searched in full."""
CACHE_MIN_NEURONS = 25
"""Maps of fewer neurons (sizes 2-4) have no cache: their full search is
as fast (timed with ``icarl.fast.run_fast`` at sizes 2-6, both cases)."""
UNBUILT = -1
"""A square's count before it is built."""
CROWDED = -2
"""A square's count when more than CELL_CAPACITY neurons are candidates."""
_HALF_CELLS = 0.5 * CELLS
_CELL_WIDTH = 2.0 / CELLS
# A square is widened by this on every side, so that an input put in it by
# the rounded (x + 1) * CELLS / 2 lies inside it for certain.
_CELL_SLACK = 1e-9
# The bound on the nearest distance is raised by this fraction: the squared
# distances the scan compares carry a few units of rounding (about 1e-16
# relative) that the bound must cover.
_BOUND_SLACK = 1e-12


@step_kernel
def cell_candidates(weights: np.ndarray, row: int, col: int, out: np.ndarray) -> int:
    """List in ``out``, ascending, every neuron that can be the nearest to
    some point of square (row, col) of the cache grid; return how many, or
    :data:`CROWDED` if more than ``out`` holds.

    No point of the square is farther from neuron k than the square's
    farthest corner, so the nearest neuron of any point there is within
    B = min_k (farthest corner of k)^2; a neuron whose nearest point of the
    square is beyond B can never win there, and every other is listed. A
    map with a weight that is not finite is CROWDED: NaN compares false,
    and the full search's answer is its own."""
    lo0 = -1.0 + row * _CELL_WIDTH - _CELL_SLACK
    hi0 = lo0 + _CELL_WIDTH + 2.0 * _CELL_SLACK
    lo1 = -1.0 + col * _CELL_WIDTH - _CELL_SLACK
    hi1 = lo1 + _CELL_WIDTH + 2.0 * _CELL_SLACK
    bound = math.inf
    for k in range(weights.shape[0]):
        w0, w1 = weights[k, 0], weights[k, 1]
        if not (math.isfinite(w0) and math.isfinite(w1)):
            return CROWDED
        far0, far1 = max(w0 - lo0, hi0 - w0), max(w1 - lo1, hi1 - w1)
        bound = min(bound, far0 * far0 + far1 * far1)
    bound *= 1.0 + _BOUND_SLACK
    count = 0
    for k in range(weights.shape[0]):
        w0, w1 = weights[k, 0], weights[k, 1]
        near0 = max(lo0 - w0, 0.0, w0 - hi0)
        near1 = max(lo1 - w1, 0.0, w1 - hi1)
        if near0 * near0 + near1 * near1 <= bound:
            if count == out.shape[0]:
                return CROWDED
            out[count] = k
            count += 1
    return count


@inline_step_kernel
def select_2d_cached(weights: np.ndarray, cells: np.ndarray, counts: np.ndarray, x0: float, x1: float) -> int:
    """:func:`select_2d` through the winner cache (``cells`` holds each
    square's candidates, ``counts`` how many, :data:`UNBUILT` before the
    square is built): the same neuron, ties included, since every neuron
    that can be nearest is a candidate and the candidates are scanned in
    ascending order with the same squared distances. Inputs outside
    [-1, 1]^2 (a noisy reading past its bound) and crowded squares are
    searched in full. ``counts`` must be reset to UNBUILT whenever the
    weights change (:func:`clear_cache`)."""
    if not (-1.0 <= x0 <= 1.0 and -1.0 <= x1 <= 1.0):
        return select_2d(weights, x0, x1)
    cell = min(int((x0 + 1.0) * _HALF_CELLS), CELLS - 1) * CELLS + min(int((x1 + 1.0) * _HALF_CELLS), CELLS - 1)
    count = counts[cell]
    if count == UNBUILT:
        count = cell_candidates(weights, cell // CELLS, cell % CELLS, cells[cell])
        counts[cell] = count
    if count == CROWDED:
        return select_2d(weights, x0, x1)
    best = cells[cell, 0]
    a, b = weights[best, 0] - x0, weights[best, 1] - x1
    best_d = a * a + b * b
    for m in range(1, count):
        k = cells[cell, m]
        a, b = weights[k, 0] - x0, weights[k, 1] - x1
        d = a * a + b * b
        if d < best_d:
            best, best_d = k, d
    return best


@step_kernel
def clear_cache(counts: np.ndarray) -> None:
    """Forget every square of the winner cache (the weights have changed)."""
    counts[:] = UNBUILT


# Eligibility. The spec's rule is: a selected neuron fires (e <- e + I), and
# every time step every eligibility decays (e <- delta e). Decaying all
# eta^2 traces every step costs O(eta^2) per step; instead each trace keeps the
# step it was last brought up to date and is decayed by delta^(elapsed steps)
# when it is next touched. The firing at step t counts I * delta^(t_end - t)
# at the end of a trial that ran t_end steps.
#
# The powers delta^n come from a table (:func:`decay_powers`) that holds the
# very values ``delta ** n`` gives (numba's float ** int, a multiplication
# per bit of n with a branch on each), since bang-bang steering chatters
# between two neurons and so needs a power at many steps.

POWERS = 1024
"""Entries of the table of delta^n: every gap of a trial of up to 1023 steps
(the default cap is 1000); a longer gap computes its power."""


@kernel
def decay_powers(decay: float, count: int) -> np.ndarray:
    """delta^n for n = 0 .. count - 1, each the value ``decay ** n`` is."""
    out = np.empty(count)
    for n in range(count):
        out[n] = decay**n
    return out


@step_kernel
def decay_by(powers: np.ndarray, decay: float, elapsed: int) -> float:
    """delta^elapsed (elapsed >= 0): from the table ``powers`` of
    :func:`decay_powers` where it reaches, else computed; the same value."""
    if elapsed < powers.shape[0]:
        return powers[elapsed]
    return decay**elapsed


@step_kernel
def fire(eligibility: np.ndarray, updated: np.ndarray, k: int, t: int, increment: float, decay: float,
         powers: np.ndarray) -> None:
    """Neuron ``k`` fires at step ``t``: decay its trace to ``t``, then add I.
    ``powers`` is the table of :func:`decay_powers` for ``decay``."""
    elapsed = t - updated[k]
    if elapsed > 0:
        eligibility[k] *= decay_by(powers, decay, elapsed)
    eligibility[k] += increment
    updated[k] = t


@step_kernel
def settle(eligibility: np.ndarray, updated: np.ndarray, t: int, decay: float, powers: np.ndarray) -> None:
    """Bring every trace up to date at time ``t`` (the trial's step count)."""
    for k in range(eligibility.shape[0]):
        elapsed = t - updated[k]
        if elapsed > 0 and eligibility[k] != 0.0:
            eligibility[k] *= decay_by(powers, decay, elapsed)
        updated[k] = t


@step_kernel
def output_update(weights: np.ndarray, eligibility: np.ndarray, sigma: float, signal: float) -> None:
    """v <- sign(v) (|v| + e sigma f), f = +1 success, -1 failure.

    A weight pushed past zero changes sign. A result of exactly zero keeps
    the old sign at the smallest normal magnitude, so that sign(v) is never 0.
    """
    for k in range(weights.shape[0]):
        if eligibility[k] == 0.0:
            continue
        v = weights[k]
        new = math.copysign(1.0, v) * (abs(v) + eligibility[k] * sigma * signal)
        if new == 0.0:
            new = math.copysign(2.2250738585072014e-308, v)
        weights[k] = new


@step_kernel
def smooth(weights: np.ndarray, size: int, width: int, beta: float, old: np.ndarray) -> None:
    """Cooperation: v_i <- (1 - beta) v_i + beta mean_{n in N_i} v_n, all i at
    once (from the weights before smoothing), N_i the Chebyshev neighborhood
    of width ``width`` on the size x size output grid (clipped at the edges).
    ``old`` is scratch space of the same length, overwritten with the weights
    before smoothing (passed in so that no kernel of a trial allocates)."""
    if beta == 0.0 or width <= 0:
        return
    for i in range(weights.shape[0]):
        old[i] = weights[i]
    for i in range(weights.shape[0]):
        r0, r1, c0, c1 = neighborhood_box(i, size, width)
        total = 0.0
        for r in range(r0, r1 + 1):  # ascending flat index, as neighborhood_2d lists them
            for c in range(c0, c1 + 1):
                total += old[r * size + c]
        new = (1.0 - beta) * old[i] + beta * total / ((r1 - r0 + 1) * (c1 - c0 + 1))
        if new == 0.0:
            new = math.copysign(2.2250738585072014e-308, old[i])
        weights[i] = new


@step_kernel
def partition_update_1d(weights: np.ndarray, inputs: np.ndarray, count: int, width: int, rate: float) -> None:
    """Replay ``inputs[:count]``: each selects its winner n, and every neuron u
    with |u - n| <= width moves toward it, w <- w + rate (x - w)."""
    size = weights.shape[0]
    for s in range(count):
        x = inputs[s]
        n = select_1d(weights, x)
        for u in range(max(n - width, 0), min(n + width, size - 1) + 1):
            weights[u] += rate * (x - weights[u])


@step_kernel
def partition_update_2d(
    weights: np.ndarray, size: int, inputs: np.ndarray, count: int, width: int, rate: float
) -> None:
    """The 2-D form of :func:`partition_update_1d` with the Chebyshev neighborhood."""
    for s in range(count):
        x0, x1 = inputs[s, 0], inputs[s, 1]
        r0, r1, c0, c1 = neighborhood_box(select_2d(weights, x0, x1), size, width)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                u = r * size + c
                weights[u, 0] += rate * (x0 - weights[u, 0])
                weights[u, 1] += rate * (x1 - weights[u, 1])


@step_kernel
def schedule(start: float, end: float, tau: float, trial: int) -> float:
    """Exponential schedule over trials: end + (start - end) exp(-trial / tau)."""
    return end + (start - end) * math.exp(-trial / tau)


@step_kernel
def width_schedule(start: float, end: float, tau: float, trial: int) -> int:
    """A neighborhood width: :func:`schedule` rounded half up to an integer."""
    return int(math.floor(schedule(start, end, tau, trial) + 0.5))
