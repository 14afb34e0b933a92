"""Neighbour search against brute force; capacities and overflow flags (cells.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import DIM, ETA, lattice

from jaxsph import capacities, driver
from jaxsph.oracle import brute, cells
from jaxsph.oracle.state import ErrorCode, Params, State

KERNEL = "cubic_spline"
BOX = np.array([1.0, 0.8, 0.6])


def _positions(kind: str, dim: int, n: int, rng, box=BOX):
    x = np.zeros((n, 3))
    if kind == "random":
        x[:, :dim] = rng.random((n, dim)) * box[:dim]
    elif kind == "clustered":   # half the particles in a blob 8x denser, across the wrap
        x[:, :dim] = rng.random((n, dim)) * box[:dim]
        half = n // 2
        x[:half, :dim] = (0.02 + rng.normal(scale=0.08, size=(half, dim))) * box[:dim]
        x[:, :dim] %= box[:dim]
    elif kind == "lattice":
        per = max(2, round((n / np.prod(box[:dim])) ** (1 / dim)))
        lat = lattice(per, dim, box)
        x = lat[:n] if lat.shape[0] >= n else lat
    return x


def _smoothing(x, dim, rng, spread, box=BOX):
    n = x.shape[0]
    h0 = ETA * (np.prod(box[:dim]) / n) ** (1 / dim)
    return h0 * np.exp(rng.uniform(0, np.log(spread), n))


def _check_against_brute(x, h, box, dim, grid=None, margin=cells.SEARCH_MARGIN,
                         level_pairs=None):
    n = x.shape[0]
    if grid is None:
        grid = capacities.allocate(x, h, box, dim, KERNEL, search_margin=margin,
                              level_pairs=level_pairs)
    s = cells.search_radius(jnp.asarray(h), dim, KERNEL, grid.search_margin)
    nb = capacities._build_jit(jnp.asarray(x), s, jnp.asarray(box), grid, dim)
    assert int(nb.error) == 0
    adj = np.asarray(brute.brute_neighbours(jnp.asarray(x), s, jnp.asarray(box), dim))
    order = np.asarray(nb.order)
    assert sorted(order.tolist()) == list(range(n))
    got = np.zeros((n, n), bool)
    for i, row in enumerate(brute.table_rows(nb, n)):
        assert row is not None, f"particle {i} has no row"
        assert len(set(row.tolist())) == row.size, "duplicate neighbour"
        got[i, row] = True
    np.testing.assert_array_equal(got, adj)
    # every particle's row is where `index` says, with the true count
    rows = np.concatenate([np.asarray(g.rows) for g in nb.groups])
    counts = np.concatenate([np.asarray(g.count) for g in nb.groups])
    idx = np.asarray(nb.index)
    np.testing.assert_array_equal(rows[idx], np.arange(n))
    np.testing.assert_array_equal(counts[idx][np.argsort(order)], adj.sum(1))
    return grid, nb


@pytest.mark.parametrize("dim", DIM)
@pytest.mark.parametrize("kind", ["random", "clustered", "lattice"])
@pytest.mark.parametrize("spread", [1.0, 10.0], ids=["h=uniform", "h=10x"])
def test_matches_brute_force(dim, kind, spread, rng):
    n = {1: 200, 2: 500, 3: 800}[dim]
    x = _positions(kind, dim, n, rng)
    h = _smoothing(x, dim, rng, spread) * (0.5 if spread > 1 else 1.0)
    # level_pairs=0: every level the spread of h allows (the default would search
    # these small sets on one level, test_level_count_follows_the_build_cost)
    grid, _ = _check_against_brute(x, h, BOX, dim, level_pairs=0)
    assert grid.levels[0].n_cells > 1
    if spread > 1:
        assert grid.n_levels >= 3     # h varies 10x: nested grids
    else:
        assert grid.n_levels <= 2


@pytest.mark.parametrize("dim", DIM)
def test_level_count_follows_the_build_cost(dim, rng):
    """`allocate` takes the fewest levels whose build tests <= level_pairs candidates."""
    n = {1: 400, 2: 1500, 3: 2000}[dim]
    x = _positions("clustered", dim, n, rng)
    h = _smoothing(x, dim, rng, 10.0) * 0.5
    s = cells.search_radius(h, dim, KERNEL, cells.SEARCH_MARGIN)
    every = capacities.allocate(x, h, BOX, dim, KERNEL, level_pairs=0)
    assert every.n_levels >= 3 and every.level_pairs == 0
    shapes = [lv.ncell for lv in every.levels]
    cost = {k: capacities.build_pairs(x, s, BOX, dim, shapes[-k:])
            for k in range(1, len(shapes) + 1)}
    # each budget at and just below each cost: the fewest levels within it (the top
    # cells kept, the finest levels dropped), else all of them
    for budget in sorted({c + d for c in cost.values() for d in (0, -1)}):
        want = min([k for k, c in cost.items() if c <= budget], default=len(shapes))
        got = capacities._level_shapes(x, s, BOX, dim, cells.GRID_MARGIN, float(s.max()),
                                  cells.MAX_LEVELS, budget)     # allocate's shapes
        assert got == shapes[-want:], (budget, cost)
    # allocate: a budget the single level fits in gives a plain cell list
    one = capacities.allocate(x, h, BOX, dim, KERNEL, level_pairs=cost[1])
    assert [lv.ncell for lv in one.levels] == shapes[-1:]
    # no level count within budget: all of them; a reallocation keeps the budget
    assert capacities.allocate(x, h, BOX, dim, KERNEL, level_pairs=1).levels == every.levels
    again = capacities.allocate(x, h * 1.5, BOX, dim, KERNEL, previous=one)
    assert again.level_pairs == cost[1]


@pytest.mark.parametrize("dim", [2, 3], ids=["dim=2", "dim=3"])
@pytest.mark.parametrize("ncell", [1, 2, 3])
def test_few_cells_per_axis(dim, ncell, rng):
    """Boxes with 1, 2 or 3 cells along an axis: a deduplicated stencil, no double count."""
    n = 400
    box = np.array([1.0, 1.0, 1.0])
    x = _positions("random", dim, n, rng, box)
    gamma_k = cells.kernels.kernel_gamma(dim, KERNEL)
    h = rng.uniform(0.5, 1.0, n) * 0.32 / (cells.SEARCH_MARGIN * gamma_k)
    shape = [ncell, 1, 1]
    for k in range(1, dim):
        shape[k] = 3 if k == 1 else 2
    grid = cells.CellGrid.single(shape, n, cell_capacity=capacities.bucket(n),
                                 max_neighbours=capacities.bucket(n))
    _check_against_brute(x, h, box, dim, grid)


@pytest.mark.parametrize("h,ncell", [(0.2, 2), (0.27, 1)], ids=["cells=2", "cells=1"])
def test_one_dimension_one_or_two_cells(h, ncell, rng):
    x = _positions("random", 1, 50, rng, np.ones(3))
    grid, nb = _check_against_brute(x, np.full(50, h), np.ones(3), 1)
    assert grid.n_levels == 1 and grid.levels[0].ncell == (ncell, 1, 1)


@pytest.mark.parametrize("dim", DIM)
def test_overflow_flags(dim, rng):
    n = {1: 200, 2: 600, 3: 1000}[dim]
    x = _positions("random", dim, n, rng)
    h = _smoothing(x, dim, rng, 1.0)
    grid = capacities.allocate(x, h, BOX, dim, KERNEL)
    s = cells.search_radius(jnp.asarray(h), dim, KERNEL, grid.search_margin)
    args = (jnp.asarray(x), s, jnp.asarray(BOX))
    nb = capacities._build_jit(*args, grid.with_capacities(max_neighbours=4), dim)
    assert int(nb.error) & ErrorCode.NEIGHBOUR_OVERFLOW
    assert int(np.max(nb.max_count)) > 4
    nb = capacities._build_jit(*args, grid.with_capacities(cell_capacity=1), dim)
    assert int(nb.error) & ErrorCode.CELL_OVERFLOW
    s_max = float(jnp.max(s))
    finer = tuple(int(np.ceil(BOX[k] / (0.5 * s_max))) if k < dim else 1 for k in range(3))
    occ = np.bincount(np.asarray(cells._cell_coords(jnp.asarray(x), jnp.asarray(BOX), finer,
                                                    dim)) @ np.array([finer[1] * finer[2],
                                                                      finer[2], 1])).max()
    fine = cells.CellGrid.single(finer, n, capacities.bucket(occ), grid.levels[0].max_neighbours)
    nb = capacities._build_jit(*args, fine, dim)
    assert int(nb.error) & ErrorCode.H_EXCEEDS_SEARCH_RADIUS


def test_bucket():
    assert [capacities.bucket(i) for i in (0, 4, 5, 8, 9, 11, 17, 33, 100, 129)] == \
        [4, 4, 5, 8, 10, 12, 20, 40, 112, 160]
    for n in range(1, 3000):
        b = capacities.bucket(n)
        assert n <= b <= max(4, 1.25 * n + 1)


def test_minimum_image():
    box = jnp.array([2.0, 1.0, 5.0])
    dx = jnp.array([[1.5, -0.7, 3.0], [-1.2, 0.3, 0.0]])
    out = cells.minimum_image(dx, box, 2)
    np.testing.assert_allclose(out, [[-0.5, 0.3, 3.0], [0.8, 0.3, 0.0]], atol=1e-15)


def test_driver_redoes_after_overflow(rng):
    """A step started with too small capacities equals one with measured capacities."""
    dim, n = 2, 400
    x = _positions("random", dim, n, rng, np.ones(3))
    v = np.zeros((n, 3))
    v[:, :dim] = rng.normal(scale=0.2, size=(n, dim))
    state = State.from_arrays(x=x, v=v, m=np.full(n, 1.0 / n), h=np.full(n, ETA / n ** 0.5),
                              u=np.ones(n))
    params = Params(dim=dim)
    state = driver.initialise(state, params)
    good = driver.allocate(state, params)
    ref = driver.step(state, params, grid=good)
    for small in (good.with_capacities(max_neighbours=8, cell_capacity=4),):
        out = driver.step(state, params, grid=small)
        assert int(out.error) == 0
        for name in ("x", "h", "rho", "a_hydro", "u_dt"):
            np.testing.assert_allclose(getattr(out, name), getattr(ref, name), rtol=1e-12,
                                       atol=1e-12 * float(jnp.max(jnp.abs(getattr(ref, name)))))


def test_build_under_jit_and_grad_is_inert(rng):
    x = _positions("random", 3, 300, rng)
    h = _smoothing(x, 3, rng, 1.0)
    grid = capacities.allocate(x, h, BOX, 3, KERNEL)

    def f(xx):
        nb = cells.build(xx, jnp.asarray(h), jnp.asarray(BOX), grid, 3)
        return jnp.sum(xx[nb.order] ** 2) + 0.0 * jnp.sum(nb.groups[0].nbr)

    g = jax.jit(jax.grad(f))(jnp.asarray(x))
    np.testing.assert_allclose(g, 2 * x, rtol=1e-14)
