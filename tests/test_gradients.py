"""The differentiable oracle: h solve, loops, steps, parameters, ensembles.

Finite differences are central, ``(f(p + eps t) - f(p - eps t)) / (2 eps)`` along a
random direction ``t`` whose components are scaled to each input's natural size:
the lattice spacing for ``x``, the velocity scale (0.3) for ``v``, the values
themselves for ``u``, ``m`` and the float parameters. With ``eps = 1e-6`` the step
is therefore ~1e-6 *relative* on every input: the truncation error is ~eps² ≈
1e-12 and the round-off ~1e-16 / eps ≈ 1e-10 (relative to the function's scale),
both far below the 1e-6 tolerance. The h solve stops at ``|Δh| <= h_tolerance h``;
at the default 1e-12 that stopping noise divided by eps is ~1e-6, so these tests
run at ``h_tolerance = 1e-14``. Measured agreement: a few 1e-9 to 1e-8.

Sizes: 64 particles in 1D and 2D, 216 in 3D (non-uniform states); the 100-step
tests run the CI-size sod_1d (450 particles, one grid level), where the step
sizes and tolerances differ for the reasons given at `RTOL_FD_VISCOUS`.
"""

import functools
import math
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import ETA, lattice
from loops import density_on_state, ghost_on_state

from jaxsph import cases, driver, gradients
from jaxsph.oracle import cells, integrate, kernels, pairs
from jaxsph.oracle.state import Params, State

#: One xdist worker for the whole file (with ``--dist loadgroup``): its tests share
#: compiled programs (the probe per dimension, the 100-step Sod programs), which are
#: most of their cost.
pytestmark = pytest.mark.xdist_group("gradients")

#: Central-difference step, relative to each input's scale (module docstring).
EPS = 1e-6
#: AD against central differences.
RTOL_FD = 1e-6
#: Forward mode against reverse mode (the same derivative, different round-off).
RTOL_MODES = 1e-9
#: The h solve's stopping tolerance in these tests (module docstring).
H_TOL = 1e-14

#: Lattice points per axis and box side of the small states, per dimension: the
#: spacing is 1/64, 1/8, 1/8 (exact binary fractions, for the support-edge test).
N_SIDE = {1: 64, 2: 8, 3: 6}
SIDE = {1: 1.0, 2: 1.0, 3: 0.75}
V_SCALE = 0.3
#: Names of the probe's outputs (`_probe`).
OUTPUTS = ("density at fixed h", "h solve", "density at solved h", "force", "one step")


# ---------------------------------------------------------------------------
# Small states and the probe


def _box(dim):
    return tuple(SIDE[dim] if k < dim else 1.0 for k in range(3))


def _nonuniform(dim: int, seed: int = 0):
    """Random, non-uniform state: a lattice stretched by a sine (density x ~2) and jittered.

    Random velocities (rms V_SCALE), energies and masses (uniform in [0.5, 1.5]
    times the mean); the first guess of h follows the local spacing of the stretch.
    """
    n, side = N_SIDE[dim], SIDE[dim]
    box = _box(dim)
    rng = np.random.default_rng(100 + seed + dim)
    x = lattice(n / side, dim, box)
    spacing = side / n
    stretch = np.ones(x.shape[0])
    for k in range(dim):
        phase = rng.uniform(0, 2 * np.pi)
        s = 2 * np.pi * x[:, k] / side
        x[:, k] += 0.3 * side / (2 * np.pi) * (np.sin(s + phase) - np.sin(phase))
        x[:, k] += rng.uniform(-0.15, 0.15, x.shape[0]) * spacing
        x[:, k] %= side
        stretch *= 1.0 + 0.3 * np.cos(s + phase)     # local spacing / mean spacing
    n_part = x.shape[0]
    v = np.zeros_like(x)
    v[:, :dim] = rng.normal(scale=V_SCALE, size=(n_part, dim))
    vol = side**dim
    state = State.from_arrays(x=x, v=v, m=rng.uniform(0.5, 1.5, n_part) * vol / n_part,
                              h=ETA * spacing * stretch ** (1.0 / dim),
                              u=rng.uniform(0.5, 1.5, n_part))
    return state, Params(dim=dim, box=box, h_tolerance=H_TOL)


def _lattice_at_rest(dim: int):
    n, side = N_SIDE[dim], SIDE[dim]
    x = lattice(n / side, dim, _box(dim))
    n_part = x.shape[0]
    state = State.from_arrays(x=x, v=np.zeros_like(x), m=np.full(n_part, side**dim / n_part),
                              h=np.full(n_part, ETA * side / n), u=np.ones(n_part))
    return state, Params(dim=dim, box=_box(dim), h_tolerance=H_TOL)


def _safe_dt(state, params):
    """A step well inside the CFL limit, from the initial arrays (host)."""
    g = float(params.gamma)
    c = np.sqrt(g * (g - 1.0) * np.asarray(state.u))
    speed = c + np.linalg.norm(np.asarray(state.v), axis=1)
    return 0.05 * float(np.min(np.asarray(state.h))) / float(np.max(speed))


@functools.lru_cache(maxsize=None)
def _grid(dim: int):
    """One grid per dimension, shared by every state of that dimension (one compile)."""
    state, params = _nonuniform(dim)
    return driver.allocate(state, params, search_margin=1.8, capacity_factor=1.5,
                              max_levels=1)


def _weights(n_part: int):
    rng = np.random.default_rng(7)
    w = {k: jnp.asarray(rng.uniform(0.5, 1.5, n_part)) for k in
         ("rho0", "div", "h", "rho", "u_dt", "h_dt", "x", "u", "rho1", "h1")}
    w.update({k: jnp.asarray(rng.uniform(0.5, 1.5, (n_part, 3))) for k in
              ("rot", "a", "v")})
    return w


def _probe(p, state, params, dt, w, grid):
    """The five scalars the loop tests differentiate (`OUTPUTS`) and the error bits.

    ``p`` holds ``x v u m`` and ``gamma alpha eta`` (`gradients.arrays_builder`).
    Density at fixed h is the density loop alone (`density.density_loop`, with
    div v and curl v); the next three come from `integrate.initialise`
    (h solve, density at it, prepare force, force, end force); the last is one
    KDK step from there.
    """
    st, pa = gradients.arrays_builder(state, params)(**p)
    side = jnp.asarray(pa.box, jnp.float64)
    dens = density_on_state(st, pa, grid)
    s0, d0 = integrate.initialise(st, pa, grid)
    s1, d1 = integrate.step(s0, pa, dt, grid)
    out = jnp.stack([
        jnp.sum(w["rho0"] * dens.rho) + jnp.sum(w["div"] * dens.div_v)
        + jnp.sum(w["rot"] * dens.rot_v),
        jnp.sum(w["h"] * s0.h) / jnp.mean(state.h),
        jnp.sum(w["rho"] * s0.rho),
        jnp.sum(w["a"] * s0.a_hydro) + jnp.sum(w["u_dt"] * s0.u_dt) + jnp.sum(w["h_dt"] * s0.h_dt),
        jnp.sum(w["x"][:, None] * jnp.sin(2 * jnp.pi * s1.x / side)) + jnp.sum(w["v"] * s1.v)
        + jnp.sum(w["u"] * s1.u) + jnp.sum(w["rho1"] * s1.rho)
        + jnp.sum(w["h1"] * s1.h) / jnp.mean(state.h),
    ])
    return out, dens.error | d0.error | d1.error


@functools.partial(jax.jit, static_argnames=("grid",))
def _probe_jvp(p, t, state, params, dt, w, grid):
    def f(q):
        return _probe(q, state, params, dt, w, grid)

    out, tan, err = jax.jvp(f, (p,), (t,), has_aux=True)
    return out, tan, err


@functools.partial(jax.jit, static_argnames=("grid",))
def _probe_grad(p, ct, state, params, dt, w, grid):
    return jax.grad(lambda q: jnp.dot(ct, _probe(q, state, params, dt, w, grid)[0]))(p)


def _primals(state, params):
    return dict(x=state.x, v=state.v, u=state.u, m=state.m,
                gamma=jnp.asarray(params.gamma, jnp.float64),
                alpha=jnp.asarray(params.alpha, jnp.float64),
                eta=jnp.asarray(params.eta, jnp.float64))


def _direction(p, dim, spacing, rng, which):
    """Random direction scaled per input (module docstring); zero outside ``which``."""
    t = {}
    for k, a in p.items():
        a = np.asarray(a)
        if k == "x":
            r = np.zeros_like(a)
            r[:, :dim] = rng.normal(size=(a.shape[0], dim)) * spacing
        elif k == "v":
            r = np.zeros_like(a)
            r[:, :dim] = rng.normal(size=(a.shape[0], dim)) * V_SCALE
        else:
            r = rng.normal(size=a.shape) * a
        t[k] = jnp.asarray(r if k in which else np.zeros_like(a))
    return t


def _shift(p, t, s):
    return {k: p[k] + s * t[k] for k in p}


def _dot(g, t):
    return float(sum(jnp.sum(g[k] * t[k]) for k in g))


DIRECTIONS = {
    "all": ("x", "v", "u", "m", "gamma", "alpha", "eta"),
    "x": ("x",),
    "v u m": ("v", "u", "m"),
    "gamma alpha eta": ("gamma", "alpha", "eta"),
}


# ---------------------------------------------------------------------------
# Loops and one step against finite differences


@pytest.mark.parametrize("dim", [1, 2, 3], ids=lambda d: f"dim={d}")
def test_loops_and_step_against_finite_differences(dim):
    """Density, h solve, force and one step: reverse, forward and FD agree (1e-6)."""
    state, params = _nonuniform(dim)
    grid = _grid(dim)
    dt = _safe_dt(state, params)
    w = _weights(state.n)
    p = _primals(state, params)
    spacing = SIDE[dim] / N_SIDE[dim]
    rng = np.random.default_rng(dim)
    zero = _direction(p, dim, spacing, rng, ())
    out, _, err = _probe_jvp(p, zero, state, params, dt, w, grid)
    assert int(err) == 0, gradients.error_names(int(err))
    grads = [_probe_grad(p, jnp.eye(len(OUTPUTS))[k], state, params, dt, w, grid)
             for k in range(len(OUTPUTS))]
    for g in grads:
        assert all(bool(jnp.all(jnp.isfinite(a))) for a in g.values())
    worst = 0.0
    for name, which in DIRECTIONS.items():
        t = _direction(p, dim, spacing, rng, which)
        _, tan, _ = _probe_jvp(p, t, state, params, dt, w, grid)
        plus = _probe_jvp(_shift(p, t, EPS), zero, state, params, dt, w, grid)[0]
        minus = _probe_jvp(_shift(p, t, -EPS), zero, state, params, dt, w, grid)[0]
        fd = np.asarray((plus - minus) / (2 * EPS))
        for k, label in enumerate(OUTPUTS):
            rev = _dot(grads[k], t)
            scale = abs(float(out[k]))
            if abs(rev) < 1e-12 * scale:     # e.g. the fixed-h density along gamma, alpha, eta
                assert abs(fd[k]) < 1e-8 * scale, (name, label, fd[k])
                continue
            assert abs(float(tan[k]) - rev) <= RTOL_MODES * abs(rev), (name, label)
            err_fd = abs(fd[k] - rev) / abs(rev)
            worst = max(worst, err_fd)
            assert err_fd <= RTOL_FD, f"{label} along {name}: AD {rev!r}, FD {fd[k]!r}"
    print(f"dim={dim}: worst |AD - FD| / |AD| = {worst:.2e}")


# ---------------------------------------------------------------------------
# The h solve: implicit derivatives


def test_h_solve_gradient_is_implicit_and_matches_finite_differences():
    """Implicit-function-theorem derivative of the converged h, both modes.

    * FD of the converged solve (eps 1e-6 relative on x and eta) against reverse mode;
    * the derivative does not depend on the first guess (0.8x or 1.25x): no
      iteration is differentiated;
    * forward mode along eta equals the closed form dh_i/d eta = d eta^(d-1) / F'_i
      with F'_i = h^d n_dh + d h^(d-1) n at the solution (the IFT itself).
    """
    dim = 2
    state, params = _nonuniform(dim, seed=3)
    grid = _grid(dim)
    w = _weights(state.n)["h"]
    spacing = SIDE[dim] / N_SIDE[dim]

    def loss(x, eta, h0):
        out, _ = ghost_on_state(state.replace(x=x, h=h0), params.replace(eta=eta), grid)
        return jnp.sum(w * out.h) / spacing

    vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))
    eta = jnp.asarray(params.eta, jnp.float64)
    (val_a, (gx_a, ge_a)) = vg(state.x, eta, state.h * 0.8)
    (val_b, (gx_b, ge_b)) = vg(state.x, eta, state.h * 1.25)
    assert float(val_a) == pytest.approx(float(val_b), rel=1e-13)
    np.testing.assert_allclose(gx_a, gx_b, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(gx_a))))
    assert float(ge_a) == pytest.approx(float(ge_b), rel=1e-10)
    rng = np.random.default_rng(5)
    t = np.zeros_like(np.asarray(state.x))
    t[:, :dim] = rng.normal(size=(state.n, dim)) * spacing
    t = jnp.asarray(t)
    fwd = jax.jit(lambda x, e: loss(x, e, state.h))
    fd_x = (fwd(state.x + EPS * t, eta) - fwd(state.x - EPS * t, eta)) / (2 * EPS)
    rev_x = float(jnp.sum(gx_a * t))
    assert abs(float(fd_x) - rev_x) <= RTOL_FD * abs(rev_x)
    de = EPS * float(eta)
    fd_e = (fwd(state.x, eta + de) - fwd(state.x, eta - de)) / (2 * de)
    assert float(fd_e) == pytest.approx(float(ge_a), rel=RTOL_FD)
    # Forward mode, and the closed form of the implicit derivative.
    out, _ = ghost_on_state(state, params, grid)
    _, dh = jax.jvp(lambda e: ghost_on_state(state, params.replace(eta=e), grid)[0].h,
                    (eta,), (jnp.asarray(1.0),))
    h, n, n_dh = (np.asarray(a) for a in (out.h, out.wcount, out.wcount_dh))
    f_prime = h**dim * n_dh + dim * h ** (dim - 1) * n
    np.testing.assert_allclose(np.asarray(dh), dim * float(eta) ** (dim - 1) / f_prime,
                               rtol=1e-12)
    assert float(jnp.sum(w * dh)) / spacing == pytest.approx(float(ge_a), rel=RTOL_MODES)


# ---------------------------------------------------------------------------
# No NaN on lattices and at the support edge


def _edge_lattice(dim: int):
    """Lattice with h pinned (h_max) where gamma_K h equals 2 spacings to the last bit."""
    state, params = _lattice_at_rest(dim)
    spacing = SIDE[dim] / N_SIDE[dim]
    r_edge = 2.0 * spacing
    gk = kernels.kernel_gamma(dim, params.kernel)
    h = r_edge / gk
    for _ in range(8):
        if gk * h == r_edge:
            break
        h = np.nextafter(h, np.inf if gk * h < r_edge else -np.inf)
    assert gk * h == r_edge
    rng = np.random.default_rng(dim)
    v = np.zeros_like(np.asarray(state.x))
    v[:, :dim] = rng.normal(scale=V_SCALE, size=(state.n, dim))
    # eta = 3 puts F(h_max) < 0: every particle is pinned at h_max, its support edge
    # passing exactly through the second lattice shell along each axis.
    state = state.replace(h=jnp.full(state.n, h, dtype=jnp.float64), v=jnp.asarray(v))
    return state, params.replace(h_max=float(h), eta=3.0), r_edge


@pytest.mark.parametrize("dim", [1, 2, 3], ids=lambda d: f"dim={d}")
def test_no_nan_gradients_on_lattice_and_at_support_edge(dim):
    grid = _grid(dim)
    spacing = SIDE[dim] / N_SIDE[dim]
    rest, params = _lattice_at_rest(dim)
    edge, edge_params, r_edge = _edge_lattice(dim)
    # The edge configuration really has pairs at r == gamma_K h (bit for bit).
    box = np.asarray(edge_params.box)
    dx = np.asarray(edge.x)[None, 0, :] - np.asarray(edge.x)
    dx -= box * np.round(dx / box)
    r = np.linalg.norm(dx, axis=-1)
    gk = kernels.kernel_gamma(dim, edge_params.kernel)
    assert np.count_nonzero(r == gk * float(edge.h[0])) >= 2
    rng = np.random.default_rng(0)
    for state, pa in ((rest, params), (edge, edge_params)):
        p = _primals(state, pa)
        w = _weights(state.n)
        dt = _safe_dt(state, pa)
        t = _direction(p, dim, spacing, rng, DIRECTIONS["all"])
        out, tan, err = _probe_jvp(p, t, state, pa, dt, w, grid)
        assert int(err) == 0, gradients.error_names(int(err))
        assert bool(jnp.all(jnp.isfinite(out))) and bool(jnp.all(jnp.isfinite(tan)))
        for k in range(len(OUTPUTS)):
            g = _probe_grad(p, jnp.eye(len(OUTPUTS))[k], state, pa, dt, w, grid)
            bad = [name for name, a in g.items() if not bool(jnp.all(jnp.isfinite(a)))]
            assert not bad, (OUTPUTS[k], bad)
    assert r_edge == 2 * spacing


# ---------------------------------------------------------------------------
# 100 steps of sod_1d; parameters; ensembles


SOD_STEPS = 100


@functools.lru_cache(maxsize=None)
def _sod():
    """CI-size sod_1d (n = 400, 450 particles), one grid level, h_tolerance 1e-14."""
    build = gradients.case_builder("sod_1d", h_tolerance=H_TOL)
    state, params = build()
    # Capacities with head-room (the test checks the run's error bits; `plan` would
    # run the 100 steps forward once more to measure them, see the Sedov test).
    grid = driver.allocate(state, params, search_margin=1.3, capacity_factor=1.5,
                              max_levels=1)
    # Half the initial CFL step 2 gamma_K cfl h / v_sig, v_sig = 2c at rest (as `plan`).
    c = np.sqrt(5.0 / 3.0 * 2.0 / 3.0 * np.asarray(state.u))
    dt = 0.5 * kernels.kernel_gamma(1, params.kernel) * float(params.cfl) * float(
        np.min(np.asarray(state.h) / c))
    pl = gradients.Plan(dt=dt, grid=grid)
    rng = np.random.default_rng(11)
    w_rho = jnp.asarray(rng.uniform(0.5, 1.5, state.n))
    w_u = jnp.asarray(rng.uniform(0.5, 1.5, state.n))
    final = gradients.final_state_fn(build, SOD_STEPS, pl.dt, pl.grid, jit=False)

    def loss(floats):
        fin, diag = final(**floats)
        return jnp.sum(w_rho * fin.rho) + jnp.sum(w_u * fin.u), (diag, fin.dt)

    @jax.jit
    def value_and_jvp(floats, t):
        return jax.jvp(loss, (floats,), (t,), has_aux=True)

    grad = jax.jit(jax.grad(lambda f: loss(f)[0]))
    return types.SimpleNamespace(build=build, plan=pl, final=final, value_and_jvp=value_and_jvp,
                                 grad=grad, w_rho=w_rho, w_u=w_u)


#: Floats of the Sod builder the 100-step test differentiates.
SOD_DIFF = gradients.SOD_FLOATS + ("gamma", "alpha", "eta")


def _sod_floats(build):
    return {k: jnp.asarray(float(build.defaults[k])) for k in SOD_DIFF}


def _check_sod_directions(sod, floats, directions, eps, rtol):
    """Reverse vs forward vs central differences along one-float and all-float directions."""
    zero = {k: jnp.zeros(()) for k in floats}
    val, _, (diag, cfl_dt) = sod.value_and_jvp(floats, zero)
    gradients.check(diag)
    assert sod.plan.dt <= float(cfl_dt)
    g = sod.grad(floats)
    assert all(math.isfinite(float(a)) and float(a) != 0.0 for a in g.values())
    # v_L, v_R are 0: their perturbation is scaled by the left sound speed instead.
    scale = {k: (float(v) if float(v) != 0 else 1.29) for k, v in floats.items()}
    worst = 0.0
    for which in directions:
        rng = np.random.default_rng(len(which))
        t = {k: jnp.asarray(rng.normal() * scale[k] if k in which else 0.0) for k in floats}
        _, tan, _ = sod.value_and_jvp(floats, t)
        rev = _dot(g, t)
        assert float(tan) == pytest.approx(rev, rel=RTOL_MODES)
        plus = sod.value_and_jvp({k: floats[k] + eps * t[k] for k in floats}, zero)[0]
        minus = sod.value_and_jvp({k: floats[k] - eps * t[k] for k in floats}, zero)[0]
        fd = float(plus - minus) / (2 * eps)
        worst = max(worst, abs(fd - rev) / abs(rev))
        assert abs(fd - rev) <= rtol * abs(rev), (which, rev, fd)
    print(f"sod_1d, 100 steps, alpha = {float(floats['alpha'])}, eps = {eps}: "
          f"worst |AD - FD| / |AD| = {worst:.2e}")
    return val


#: Through 100 steps with viscosity. Monaghan's mu_ij = min(v_ij.x_ij, 0)/r switches
#: on and off as pairs turn from receding to approaching, so the 100-step map is
#: only piecewise smooth (kinks in parameter space, as dense as such switches),
#: and the standard state v_L = v_R = 0 sits on one (the viscous term ~ d|d| for a
#: velocity perturbation d at rest). Central differences then carry an O(eps)
#: error along v_L, v_R: measured 3e-6 at eps = 1e-6, 2.5e-5 at 1e-5, 1.1e-4 at 1e-4
#: (while reverse and forward mode agree to 1e-12); the other floats agree to
#: <= 2e-7. Hence this tolerance at eps = 1e-6.
RTOL_FD_VISCOUS = 1e-5
#: Without viscosity the map is smooth, and the limit is the forward map's noise
#: (round-off, and h solves that stop within 1e-14: ~4e-14 of the loss, measured),
#: which divided by eps = 1e-6 is ~1e-6 of the smaller directional derivatives.
#: The optimal central step for a noise delta is ~(delta / f3)^(1/3) (f3 the third
#: derivative): eps = 1e-5 (relative) here; measured <= 2e-7.
EPS_SMOOTH_100 = 1e-5


def test_gradient_through_100_steps_of_sod_1d():
    """Reverse and forward mode through 100 checkpointed steps, against central FD.

    With respect to the six Sod state floats and gamma, alpha, eta, through
    `gradients.case_builder` (the initial arrays follow from them): at the
    standard state (alpha = 0.8; eps = 1e-6 relative, `RTOL_FD_VISCOUS`) and
    without viscosity (alpha = 0, where the map is smooth: eps = 1e-5 relative,
    `EPS_SMOOTH_100`, and `RTOL_FD`), with the same compiled programs (alpha is
    a traced float).
    """
    sod = _sod()
    floats = _sod_floats(sod.build)
    val = _check_sod_directions(sod, floats, [("P_L",), ("v_L",), ("eta",), tuple(floats)],
                                EPS, RTOL_FD_VISCOUS)
    assert float(val) != 0.0
    inviscid = {**floats, "alpha": jnp.asarray(0.0)}
    _check_sod_directions(sod, inviscid, [("P_L",), ("v_L",), tuple(floats)], EPS_SMOOTH_100,
                          RTOL_FD)


def test_ensemble_of_sod_pressure_ratios_in_one_call():
    """jax.vmap over 8 left pressures (ratios 8 ... 12.5) in one compiled call."""
    sod = _sod()
    build, final, value_and_jvp = sod.build, sod.final, sod.value_and_jvp
    p_left = jnp.linspace(0.8, 1.25, 8)
    run = gradients.ensemble(lambda p: final(P_L=p))
    states, diag = run(p_left)
    gradients.check(diag)
    assert states.rho.shape == (8, build.info.n_particles)
    # Members agree with single runs (the jvp program's value) to round-off.
    floats = _sod_floats(build)
    zero = {k: jnp.zeros(()) for k in floats}
    w_rho, w_u = np.asarray(sod.w_rho), np.asarray(sod.w_u)
    for i in (0, 7):
        single = value_and_jvp({**floats, "P_L": p_left[i]}, zero)[0]
        batch = np.sum(w_rho * np.asarray(states.rho[i])) + np.sum(w_u * np.asarray(states.u[i]))
        assert float(batch) == pytest.approx(float(single), rel=1e-12)
    # More pressure on the left: more kinetic energy in the waves.
    kinetic = 0.5 * np.sum(np.asarray(states.m) * np.sum(np.asarray(states.v) ** 2, axis=2),
                           axis=1)
    assert np.all(np.diff(kinetic) > 0)


def test_sedov_energy_and_time_step_derivatives():
    """d/d(E0, dt, gamma) of a 1D Sedov blast through 20 steps (forward mode) against FD.

    Sedov's E0 enters the hot particles' u through `gradients.case_builder`; the
    fixed dt (from `gradients.plan`: half the initial CFL step) is differentiable
    too (it enters the step arithmetic exactly).
    """
    build = gradients.case_builder("sedov_1d", n=101, h_tolerance=H_TOL)
    state, params = build()
    n_steps = 20
    # Cells of twice the search radius: the blast's growing h never outruns them.
    pl = gradients.plan(state, params, n_steps, max_levels=1, grid_margin=2.0)
    grid, dt = pl.grid, pl.dt
    assert grid.levels[0].ncell[1:] == (1, 1) and len(grid.levels) == 1
    # Plans chunk big levels for reverse mode; a reallocation keeps that.
    assert grid.row_chunk_pairs == gradients.GRADIENT_ROW_CHUNK_PAIRS < cells.ROW_CHUNK_PAIRS
    assert driver.allocate(state, params, previous=grid).row_chunk_pairs == \
        gradients.GRADIENT_ROW_CHUNK_PAIRS
    rng = np.random.default_rng(3)
    w_rho = jnp.asarray(rng.uniform(0.5, 1.5, state.n))
    w_u = jnp.asarray(rng.uniform(0.5, 1.5, state.n))

    def loss(f):
        st, pa = build(E0=f["E0"], gamma=f["gamma"])
        fin, diag = gradients.simulate(st, pa, n_steps, f["dt"], grid)
        return jnp.sum(w_rho * fin.rho) + jnp.sum(w_u * fin.u), (diag, fin.dt)

    jvp = jax.jit(lambda f, t: jax.jvp(loss, (f,), (t,), has_aux=True))
    floats = {k: jnp.asarray(v) for k, v in dict(E0=1.0, gamma=5.0 / 3.0, dt=dt).items()}
    zero = {q: jnp.zeros(()) for q in floats}
    _, _, (diag, cfl_dt) = jvp(floats, zero)
    gradients.check(diag)
    assert dt <= float(cfl_dt)
    for k in floats:
        e = {q: jnp.asarray(float(q == k) * float(floats[q])) for q in floats}
        fd = float(jvp({q: floats[q] + EPS * e[q] for q in floats}, zero)[0]
                   - jvp({q: floats[q] - EPS * e[q] for q in floats}, zero)[0]) / (2 * EPS)
        tan = float(jvp(floats, e)[1])
        assert tan != 0.0
        assert abs(fd - tan) <= RTOL_FD * abs(tan), (k, tan, fd)


def test_plan_rejects_missing_dt_and_reports_errors():
    sod = _sod()
    build, pl = sod.build, sod.plan
    state, params = build()
    with pytest.raises(ValueError, match="fixed dt"):
        gradients.simulate(state, params, 3, None, pl.grid)
    diag = integrate.StepDiag.zero(state.n, 1)
    gradients.check(diag)
    bad = diag._replace(error=jnp.asarray([0, 2, 0], jnp.int32))     # one member of a batch
    with pytest.raises(RuntimeError, match="NEIGHBOUR_OVERFLOW"):
        gradients.check(bad)
    with pytest.raises(TypeError, match="unknown float"):
        build(P_left=1.0)
    assert cases.get_case("sod_1d").kind == "sod"


def _count_primitive(jaxpr, name: str) -> int:
    """Equations of primitive ``name`` in a jaxpr, sub-jaxprs (scan, cond, remat) included."""
    total = 0
    for eqn in jaxpr.eqns:
        total += eqn.primitive.name == name
        for value in eqn.params.values():
            for sub in value if isinstance(value, (tuple, list)) else (value,):
                sub = getattr(sub, "jaxpr", sub)       # ClosedJaxpr -> Jaxpr
                if hasattr(sub, "eqns"):
                    total += _count_primitive(sub, name)
    return total


def test_backward_pass_of_a_step_reruns_no_newton_loop():
    """The checkpointed step keeps its converged h solve and tables (`gradients.step_policy`).

    Its backward pass recomputes the floating-point pair terms, but neither the
    Newton ``while`` loop of the h solve (nor the rebuild branch's) nor the
    neighbour search: the backward jaxpr holds no ``while`` at all, while the
    forward one holds the h solve's. Without the `ghost.H_SOLVE_NAME` names the
    backward reran both loops.
    """
    state, params = _nonuniform(1)
    grid = _grid(1)
    dt = _safe_dt(state, params)
    init, _ = integrate.initialise(state, params, grid)

    def f(x):
        final, _ = gradients.evolve(init.replace(x=x), params, 2, dt, grid)
        return jnp.sum(final.rho)

    forward = jax.make_jaxpr(f)(init.x).jaxpr
    _, backward = jax.vjp(f, init.x)
    assert _count_primitive(forward, "while") >= 1
    assert _count_primitive(jax.make_jaxpr(backward)(1.0).jaxpr, "while") == 0


@pytest.mark.parametrize("dim", [1, 3], ids=lambda d: f"dim={d}")
def test_row_chunked_tables_give_the_same_values_and_gradients(dim):
    """`pairs.rowwise` in row chunks (`pairs.PairRows`) = the whole table at once.

    A big level is applied chunk by chunk (each chunk computes its own geometry,
    under ``jax.checkpoint``), with the last chunk padded. Forced here on a
    small state by lowering the grid's ``row_chunk_pairs``, the five probe
    scalars (density, h solve, force, one step) and their gradients with respect
    to ``x v u m gamma alpha eta`` must agree with the unchunked ones to round-off.
    """
    state, params = _nonuniform(dim)
    grid = _grid(dim)
    dt = _safe_dt(state, params)
    p = _primals(state, params)
    w = _weights(state.n)

    def probe_and_grad(grid):
        f = functools.partial(_probe, state=state, params=params, dt=dt, w=w, grid=grid)
        value, err = jax.jit(f)(p)
        grad = jax.jit(jax.grad(lambda q: jnp.sum(f(q)[0])))(p)
        assert int(err) == 0
        return np.asarray(value), grad

    whole_value, whole_grad = probe_and_grad(grid)
    (level,) = grid.levels
    rows, k = level.rows, level.max_neighbours
    chunks = next(c for c in (3, 5, 7) if rows % c)            # a padded last chunk
    grid = grid.replace(row_chunk_pairs=-(-rows * k // chunks))
    assert pairs.row_chunks(rows, k, grid.row_chunk_pairs) == chunks
    nb = cells.build(state.x, cells.search_radius(state.h, dim, params.kernel,
                                                  grid.search_margin),
                     jnp.asarray(params.box), grid, dim)
    group = pairs.pair_geometry(state.x, nb, params.box, dim, grid.row_chunk_pairs).groups[0]
    assert isinstance(group, pairs.PairRows) and group.chunks == chunks
    value, grad = probe_and_grad(grid)
    np.testing.assert_allclose(value, whole_value, rtol=1e-13)
    for key in whole_grad:
        np.testing.assert_allclose(np.asarray(grad[key]), np.asarray(whole_grad[key]),
                                   rtol=1e-11, atol=1e-13 * float(np.max(np.abs(
                                       np.asarray(whole_grad[key])))), err_msg=key)
