"""Each equation of spec section 2, one kernel at a time."""

import math

import numpy as np
import pytest
from numba import njit

from icarl import network


def test_chebyshev_distance_and_neighborhood():
    size = 5
    assert network.chebyshev(0, 24, size) == 4
    assert network.chebyshev(12, 18, size) == 1  # (2,2) to (3,3): diagonal is 1
    assert network.chebyshev(12, 14, size) == 2
    hood = network.neighborhood_2d(12, size, 1)
    assert sorted(hood) == [6, 7, 8, 11, 12, 13, 16, 17, 18]
    assert list(network.neighborhood_2d(0, size, 1)) == [0, 1, 5, 6]  # clipped at the corner
    assert list(network.neighborhood_2d(7, size, 0)) == [7]
    for center in range(size * size):
        for width in range(4):
            got = set(network.neighborhood_2d(center, size, width))
            want = {u for u in range(size * size) if network.chebyshev(center, u, size) <= width}
            assert got == want


def test_select_1d_nearest_with_lowest_tie_break():
    w = np.array([-0.5, 0.0, 0.5, 0.0])
    assert network.select_1d(w, 0.1) == 1
    assert network.select_1d(w, 0.0) == 1  # units 1 and 3 tie exactly: lowest wins
    assert network.select_1d(w, 0.25) == 1  # equidistant from 0.0 and 0.5: lowest
    assert network.select_1d(w, 0.26) == 2
    assert network.select_1d(w, -9.0) == 0


def test_select_2d_nearest_with_lowest_tie_break():
    w = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    assert network.select_2d(w, 0.9, 0.1) == 1
    assert network.select_2d(w, 0.5, 0.5) == 0  # all four tie
    assert network.select_2d(w, 0.5, 0.9) == 2  # 2 and 3 tie
    assert network.select_2d(w, 2.0, 2.0) == 3


@pytest.mark.parametrize("size", [2, 3, 4, 7, 8, 10])
def test_select_2d_is_the_first_nearest_of_a_plain_scan(size):
    """The two-lane scan picks what the first minimum of all distances picks,
    on odd and even neuron counts, with ties on a coarse lattice."""
    rng = np.random.default_rng(size)
    for coarse in (False, True):
        w = rng.uniform(-1, 1, (size * size, 2))
        inputs = rng.uniform(-1.2, 1.2, (500, 2))
        if coarse:  # many exact ties
            w, inputs = np.round(w * 2) / 2, np.round(inputs * 4) / 4
        for x0, x1 in inputs:
            d = (w[:, 0] - x0) ** 2 + (w[:, 1] - x1) ** 2
            assert network.select_2d(w, x0, x1) == int(np.argmin(d))


def _empty_cache(capacity=network.CELL_CAPACITY):
    squares = network.CELLS * network.CELLS
    return np.zeros((squares, capacity), dtype=np.int32), np.full(squares, network.UNBUILT, dtype=np.int32)


def _cache_inputs(rng, n):
    """Inputs over and past [-1, 1]^2, with exact square edges, the corners
    and the square's own edges +-1 ulp, where a rounded square index errs."""
    edges = -1.0 + np.arange(network.CELLS + 1) * (2.0 / network.CELLS)
    edges = np.concatenate([edges, np.nextafter(edges, 2.0), np.nextafter(edges, -2.0)])
    inputs = [rng.uniform(-1.1, 1.1, (n, 2)), rng.choice(edges, (n, 2)),
              np.column_stack([rng.choice(edges, n), rng.uniform(-1, 1, n)]),
              [[1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [np.nan, 0.0], [0.0, np.inf]]]
    return np.concatenate(inputs)


@pytest.mark.parametrize("layout", ["uniform", "lattice", "cluster", "coarse"])
def test_the_winner_cache_picks_what_select_2d_picks(layout):
    """Through the cache, every input gets select_2d's neuron, ties and
    square edges included, and the squares it builds list at most
    CELL_CAPACITY neurons."""
    rng = np.random.default_rng(5)
    size = 8
    if layout == "uniform":
        w = rng.uniform(-1, 1, (size * size, 2))
    elif layout == "lattice":  # many exact ties between neighbours
        g = (2.0 * np.arange(size) + 1.0 - size) / size
        w = np.array([[a, b] for a in g for b in g])
    elif layout == "cluster":  # a trained map's weights bunch up: crowded squares
        w = rng.normal(0.3, 0.02, (size * size, 2))
    else:
        w = np.round(rng.uniform(-1, 1, (size * size, 2)) * 2) / 2
    inputs = _cache_inputs(rng, 3000)
    if layout == "coarse":
        inputs = np.concatenate([inputs, np.round(inputs * 4) / 4])
    cells, counts = _empty_cache()
    for x0, x1 in inputs:
        assert network.select_2d_cached(w, cells, counts, x0, x1) == network.select_2d(w, x0, x1), (x0, x1)
    built = counts[counts != network.UNBUILT]
    assert len(built) > 0
    assert np.all((built == network.CROWDED) | ((built >= 1) & (built <= network.CELL_CAPACITY)))
    if layout == "cluster":
        assert np.any(built == network.CROWDED)
    if layout == "uniform":
        assert np.all(built != network.CROWDED) and built.mean() < 16  # the point: far fewer than 64


def test_a_cache_square_lists_every_neuron_that_wins_in_it():
    """A square's list holds each neuron that is the nearest for some input
    in the square, found by a dense scan of it, and is ascending."""
    rng = np.random.default_rng(9)
    w = rng.uniform(-1, 1, (64, 2))
    out = np.zeros(64, dtype=np.int32)
    width = 2.0 / network.CELLS
    for row, col in [(0, 0), (7, 8), (15, 15), (3, 12)]:
        count = network.cell_candidates(w, row, col, out)
        listed = list(out[:count])
        assert listed == sorted(listed)
        a = np.linspace(-1 + row * width, -1 + (row + 1) * width, 40)
        b = np.linspace(-1 + col * width, -1 + (col + 1) * width, 40)
        winners = {network.select_2d(w, x0, x1) for x0 in a for x1 in b}
        assert winners <= set(listed)
    assert network.cell_candidates(w, 7, 8, np.zeros(1, dtype=np.int32)) == network.CROWDED


def test_a_map_with_a_weight_that_is_not_finite_is_searched_in_full():
    """NaN compares false, so no square could list a NaN neuron that the
    full search (which keeps neuron 0 when its distance is NaN) picks."""
    rng = np.random.default_rng(2)
    for bad in (np.nan, np.inf, -np.inf):
        w = rng.uniform(-1, 1, (64, 2))
        w[0, 0] = bad
        cells, counts = _empty_cache()
        for x0, x1 in rng.uniform(-1, 1, (300, 2)):
            assert network.select_2d_cached(w, cells, counts, x0, x1) == network.select_2d(w, x0, x1)
        built = counts[counts != network.UNBUILT]
        assert len(built) > 0 and np.all(built == network.CROWDED)


def test_a_cleared_cache_forgets_old_weights():
    """A square built from old weights answers for them until cleared: this
    is why learn() clears the cache when the partition moves."""
    w = np.array([[0.0, 0.0], [0.9, 0.9]])
    cells, counts = _empty_cache()
    assert network.select_2d_cached(w, cells, counts, 0.01, 0.01) == 0
    w[1] = [0.01, 0.01]  # neuron 1 now sits on the input, but the square lists only 0
    assert network.select_2d_cached(w, cells, counts, 0.01, 0.01) == 0
    network.clear_cache(counts)
    assert np.all(counts == network.UNBUILT)
    assert network.select_2d_cached(w, cells, counts, 0.01, 0.01) == 1


def test_eligibility_fire_and_decay_match_the_per_step_rule():
    rng = np.random.default_rng(1)
    n, steps, inc, delta = 6, 300, 1.0, 0.97
    fired = rng.integers(0, n, steps)
    lazy, stamp = np.zeros(n), np.zeros(n, dtype=np.int64)
    eager = np.zeros(n)
    powers = network.decay_powers(delta, network.POWERS)
    for t, k in enumerate(fired):
        network.fire(lazy, stamp, int(k), t, inc, delta, powers)
        eager[k] += inc  # fire ...
        eager *= delta  # ... then every trace decays at the end of the step
    network.settle(lazy, stamp, steps, delta, powers)
    np.testing.assert_allclose(lazy, eager, rtol=1e-12)
    # One firing at the last step counts I * delta; none decays to zero trace.
    e, s = np.zeros(2), np.zeros(2, dtype=np.int64)
    network.fire(e, s, 0, 9, 2.0, 0.5, network.decay_powers(0.5, network.POWERS))
    network.settle(e, s, 10, 0.5, network.decay_powers(0.5, network.POWERS))
    assert list(e) == [1.0, 0.0]


def test_no_decay_counts_firings():
    e, s = np.zeros(3), np.zeros(3, dtype=np.int64)
    powers = network.decay_powers(1.0, network.POWERS)
    for t, k in enumerate([0, 0, 2, 0]):
        network.fire(e, s, k, t, 1.0, 1.0, powers)
    network.settle(e, s, 4, 1.0, powers)
    assert list(e) == [3.0, 0.0, 1.0]


@njit
def _power(decay, n):
    return decay**n


@pytest.mark.parametrize("decay", [0.9, 0.98, 0.995, 0.123456789])
def test_the_table_of_powers_holds_what_the_power_gives_and_gaps_past_it_compute_it(decay):
    """The table must hold the very values ``decay ** n`` gives, bit for
    bit (numba's float ** int multiplies per bit of n, which libm's pow does
    not match), so that the decay is the same with or without it; a gap past
    the table's end computes the same power."""
    powers = network.decay_powers(decay, network.POWERS)
    assert powers.shape == (network.POWERS,)
    assert [powers[n] for n in range(network.POWERS)] == [_power(decay, n) for n in range(network.POWERS)]
    assert powers[1] == decay and powers[0] == 1.0
    assert sum(powers[n] != math.pow(decay, n) for n in range(network.POWERS)) > 0  # libm's would differ
    for gap in (1, 2, 37, network.POWERS - 1, network.POWERS, network.POWERS + 1, 5000):
        e, s = np.array([0.75]), np.array([3], dtype=np.int64)
        network.fire(e, s, 0, 3 + gap, 0.5, decay, powers)
        assert e[0] == 0.75 * _power(decay, gap) + 0.5, gap
        e, s = np.array([0.75]), np.array([3], dtype=np.int64)
        network.settle(e, s, 3 + gap, decay, powers)
        assert e[0] == 0.75 * _power(decay, gap), gap


def test_output_update_preserves_sign_and_flips_past_zero():
    v = np.array([0.5, -0.5, 0.1, -0.1, 0.3])
    e = np.array([1.0, 1.0, 1.0, 1.0, 0.0])
    network.output_update(v, e, 0.2, +1.0)  # success: magnitudes grow
    np.testing.assert_allclose(v, [0.7, -0.7, 0.3, -0.3, 0.3])
    network.output_update(v, e, 0.5, -1.0)  # failure: shrink by e*sigma, past zero flips
    np.testing.assert_allclose(v, [0.2, -0.2, -0.2, 0.2, 0.3])


def test_output_update_never_makes_an_exact_zero():
    v = np.array([0.25, -0.25])
    network.output_update(v, np.array([1.0, 1.0]), 0.25, -1.0)
    assert np.all(v != 0.0)
    assert v[0] > 0 and v[1] < 0  # exactly at zero keeps its old sign
    assert np.all(np.abs(v) < 1e-300)


def test_smoothing_with_neighborhood_mean():
    size = 3
    v = np.arange(1.0, 10.0)  # 3x3 grid, 1..9
    out = v.copy()
    network.smooth(out, size, 1, 0.5, np.empty(9))
    for i in range(9):
        hood = [u for u in range(9) if network.chebyshev(i, u, size) <= 1]
        want = 0.5 * v[i] + 0.5 * v[hood].mean()
        assert out[i] == pytest.approx(want)
    same = v.copy()
    network.smooth(same, size, 1, 0.0, np.empty(9))
    np.testing.assert_array_equal(same, v)
    full = v.copy()
    network.smooth(full, size, 2, 1.0, np.empty(9))
    np.testing.assert_allclose(full, np.full(9, 5.0))


def test_partition_update_1d_moves_winner_and_neighbors():
    w = np.array([-1.0, 0.0, 1.0, 2.0])
    network.partition_update_1d(w, np.array([0.2]), 1, 1, 0.5)
    # winner is unit 1; units 0..2 move half way toward 0.2; unit 3 stays.
    np.testing.assert_allclose(w, [-0.4, 0.1, 0.6, 2.0])
    w2 = np.array([-1.0, 0.0, 1.0])
    network.partition_update_1d(w2, np.array([0.2, 5.0]), 1, 0, 1.0)  # count=1: only first input
    np.testing.assert_allclose(w2, [-1.0, 0.2, 1.0])


def test_partition_update_2d_uses_chebyshev_neighborhood():
    size = 3
    w = np.zeros((9, 2))
    w[:, 0] = np.repeat([-1.0, 0.0, 1.0], 3)
    w[:, 1] = np.tile([-1.0, 0.0, 1.0], 3)
    before = w.copy()
    network.partition_update_2d(w, size, np.array([[-1.0, -1.0]]), 1, 1, 0.5)
    moved = {u for u in range(9) if not np.allclose(w[u], before[u])}
    assert moved == {1, 3, 4}  # unit 0 is already at the input; 1, 3, 4 are its neighbors
    np.testing.assert_allclose(w[4], [-0.5, -0.5])


def test_schedules():
    assert network.schedule(1.0, 0.1, 100.0, 0) == 1.0
    assert network.schedule(1.0, 0.1, 100.0, 100) == pytest.approx(0.1 + 0.9 / math.e)
    assert network.schedule(1.0, 0.1, 100.0, 10**6) == pytest.approx(0.1)
    assert network.width_schedule(3.0, 0.0, 10.0, 0) == 3
    assert network.width_schedule(3.0, 0.0, 10.0, 1000) == 0
    assert network.width_schedule(2.5, 2.5, 10.0, 5) == 3  # half rounds up
