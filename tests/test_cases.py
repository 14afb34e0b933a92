"""Built-in cases (cases.md): counts, lattices, densities, energies, units."""

import jax

jax.config.update("jax_enable_x64", True)

import math  # noqa: E402

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxsph import cases, checks, units  # noqa: E402

ETA = 1.2348  # cases.md
RTOL_LATTICE = 1e-14  # densities and masses from lattice arithmetic, a few roundings

#: cases.md particle counts: (name, size) -> N
EXPECTED_N = {
    ("sod_1d", "ci"): 400 + 50,
    ("sod_1d", "full"): 800 + 100,
    ("sod_2d", "ci"): 2 * (64 * 32 + 24 * 12),  # centred square lattices
    ("sod_2d", "full"): 2 * (128 * 64 + 48 * 24),
    ("sod_3d", "ci"): 18_432,
    ("sod_3d", "full"): 147_456,
    ("sedov_1d", "ci"): 1001,
    ("sedov_1d", "full"): 1001,
    ("sedov_2d", "ci"): 64**2,
    ("sedov_2d", "full"): 128**2,
    ("sedov_3d", "ci"): 32**3,
    ("sedov_3d", "full"): 64**3,
}
BOX = {"sod_1d": (2, 1, 1), "sod_2d": (2, 0.5, 1), "sod_3d": (2, 0.5, 0.5),
       "sedov_1d": (1, 1, 1), "sedov_2d": (1, 1, 1), "sedov_3d": (1, 1, 1)}
SOD_RHO_R = {1: 0.125, 2: 0.140625, 3: 0.125}
HOT = {1: 3, 2: 12, 3: 32}

ALL = sorted(EXPECTED_N)


@pytest.fixture(scope="module")
def built():
    cache = {}

    def get(name, size="ci"):
        if (name, size) not in cache:
            cache[name, size] = cases.build_ics(name, size)
        return cache[name, size]
    return get


@pytest.mark.parametrize("name,size", ALL, ids=[f"{n}-{s}" for n, s in ALL])
def test_counts_box_dim(built, name, size):
    state, params, info = built(name, size)
    assert state.n == EXPECTED_N[name, size] == info.n_particles
    assert cases.CASES[name].n_particles(info.n) == state.n
    assert params.box == BOX[name] and info.box == params.box
    assert params.dim == info.dim == int(name[-2])
    assert params.gamma == 5 / 3 and params.eta == ETA and params.cfl == 0.1
    assert params.alpha == 0.8 and params.kernel == "cubic_spline"
    x = np.asarray(state.x)
    box = np.asarray(params.box)
    assert np.all(x[:, : params.dim] >= 0) and np.all(x[:, : params.dim] < box[: params.dim])
    assert np.all(x[:, params.dim:] == 0) and np.all(np.asarray(state.v)[:, params.dim:] == 0)
    np.testing.assert_array_equal(np.asarray(state.id), np.arange(state.n))
    for field in ("rho", "pressure", "a_hydro", "u_dt"):
        assert np.all(np.asarray(getattr(state, field)) == 0)  # uninitialised
    assert state.x.dtype == jnp.float64
    # No two particles share a position (SWIFT aborts on that).
    assert np.unique(x, axis=0).shape[0] == state.n


@pytest.mark.parametrize("name,size", ALL, ids=[f"{n}-{s}" for n, s in ALL])
def test_equal_masses(built, name, size):
    m = np.asarray(built(name, size)[0].m)
    np.testing.assert_allclose(m, m[0], rtol=RTOL_LATTICE, atol=0)


def _sides(state):
    return np.asarray(state.x)[:, 0] < 1.0


@pytest.mark.parametrize("name,size", [k for k in ALL if k[0].startswith("sod")],
                         ids=[f"{n}-{s}" for n, s in ALL if n.startswith("sod")])
def test_sod_states_and_lattices(built, name, size):
    state, params, info = built(name, size)
    d = params.dim
    left = _sides(state)
    vol_half = float(np.prod(np.asarray(params.box)[:d])) / 2
    m = np.asarray(state.m)
    rho_l = m[left].sum() / vol_half
    rho_r = m[~left].sum() / vol_half
    assert rho_l == pytest.approx(1.0, rel=RTOL_LATTICE)
    assert rho_r == pytest.approx(SOD_RHO_R[d], rel=RTOL_LATTICE)
    u = np.asarray(state.u)
    np.testing.assert_allclose(u[left], 1.0 / ((5 / 3 - 1) * 1.0), rtol=1e-15)
    np.testing.assert_allclose(u[~left], 0.1 / ((5 / 3 - 1) * SOD_RHO_R[d]), rtol=1e-15)
    assert np.all(np.asarray(state.v) == 0)
    # h = eta x the local mean spacing (V/N)^(1/d) of each lattice
    h = np.asarray(state.h)
    for side in (left, ~left):
        spacing = (vol_half / side.sum()) ** (1 / d)
        np.testing.assert_allclose(h[side], ETA * spacing, rtol=RTOL_LATTICE)
    assert info.reference["x0"] == 1.0
    assert info.reference["left"] == (1.0, 0.0, 1.0)
    assert info.reference["right"] == (SOD_RHO_R[d], 0.0, 0.1)
    assert info.t_end == 0.2


def test_sod_1d_lattice_is_cell_centred(built):
    state, _, _ = built("sod_1d")
    x = np.asarray(state.x)[:, 0]
    np.testing.assert_allclose(x[:400], (np.arange(400) + 0.5) / 400, rtol=1e-15)
    np.testing.assert_allclose(x[400:], 1 + (np.arange(50) + 0.5) / 50, rtol=1e-15)


def test_sod_3d_is_bcc(built):
    """Each left block: a cubic lattice at spacing 1/32 plus itself shifted by 1/64."""
    state, _, _ = built("sod_3d")
    x = np.asarray(state.x)
    block = x[(x[:, 0] < 0.5)]
    assert block.shape[0] == 2 * 16**3
    k = np.round(block * 32 * 4).astype(int)  # in units of a quarter spacing
    assert set(np.unique(k % 4)) == {1, 3}
    corner = np.all(k % 4 == 1, axis=1)
    body = np.all(k % 4 == 3, axis=1)
    assert corner.sum() == body.sum() == 16**3
    # the second block is the first shifted by 0.5 along x
    second = x[(x[:, 0] >= 0.5) & (x[:, 0] < 1.0)]
    np.testing.assert_allclose(second - [0.5, 0, 0], block, rtol=0, atol=1e-15)


@pytest.mark.parametrize("name,size", [k for k in ALL if k[0].startswith("sedov")],
                         ids=[f"{n}-{s}" for n, s in ALL if n.startswith("sedov")])
def test_sedov_energy_and_hot_particles(built, name, size):
    state, params, info = built(name, size)
    d = params.dim
    m, u, x = np.asarray(state.m), np.asarray(state.u), np.asarray(state.x)
    u0 = 1e-6 / ((5 / 3 - 1) * 1.0)
    hot = u > 1.0
    assert hot.sum() == HOT[d] == info.reference["n_hot"]
    np.testing.assert_array_equal(np.flatnonzero(hot), info.reference["hot_index"])
    np.testing.assert_allclose(u[~hot], u0, rtol=1e-15)
    assert (m[hot] * u[hot]).sum() == pytest.approx(1.0, rel=1e-14)
    total = (m * u).sum()
    assert total == pytest.approx(1.0 + (state.n - HOT[d]) * m[0] * u0, rel=1e-14)
    assert m.sum() == pytest.approx(1.0, rel=RTOL_LATTICE)  # rho0 = 1 in a unit box
    # the hot particles are the innermost complete shells about the centre
    r_hot = np.linalg.norm(x[hot, :d] - 0.5, axis=1)
    r_cold = np.linalg.norm(x[~hot, :d] - 0.5, axis=1)
    assert r_hot.max() < r_cold.min() - 1e-12
    n = info.n
    np.testing.assert_allclose(np.asarray(state.h), ETA / n, rtol=1e-15)
    assert info.t_end == 0.05
    assert info.reference["R_end"] == pytest.approx({1: 0.16065, 2: 0.25799, 3: 0.34747}[d],
                                                    abs=1e-5)


def test_sedov_shell_structure():
    # 2D: 4 + 8 nearest, 3D: 8 + 24 nearest for even n (centre at a lattice-cell corner)
    for dim, n, shells in ((2, 64, [4, 8, 4]), (3, 32, [8, 24, 24]), (1, 1001, [1, 2, 2])):
        d2 = cases._shells(dim, n)
        sizes = np.unique(d2, return_counts=True)[1]
        assert list(sizes[: len(shells)]) == shells


def test_sedov_1d_centre_particle(built):
    state, _, info = built("sedov_1d")
    x = np.asarray(state.x)[:, 0]
    assert x[500] == 0.5
    np.testing.assert_array_equal(info.reference["hot_index"], [499, 500, 501])


@pytest.mark.parametrize("name,n,n_hot", [("sedov_1d", 1001, 2), ("sedov_1d", 1000, 3),
                                          ("sedov_2d", 64, 10), ("sedov_2d", 63, 12),
                                          ("sedov_3d", 32, 30), ("sedov_3d", 31, 32)])
def test_sedov_cut_shell_refused(name, n, n_hot):
    with pytest.raises(ValueError, match="cuts a lattice shell"):
        cases.build_ics(name, n=n, n_hot=n_hot)


def test_sedov_other_complete_shells_accepted():
    state, _, info = cases.build_ics("sedov_2d", n=32, n_hot=4)
    assert (np.asarray(state.u) > 1).sum() == 4
    state, _, info = cases.build_ics("sedov_1d", n=1000, n_hot=2)
    assert (np.asarray(state.u) > 1).sum() == 2


def test_ism_units():
    u = pytest.importorskip("astropy.units")
    const = pytest.importorskip("astropy.constants")
    state, params, info = cases.build_ics("sedov_3d", units="ism")
    system = info.units
    assert system == units.ism()
    m, e = np.asarray(state.m), np.asarray(state.u)
    hot = np.zeros(state.n, bool)
    hot[info.reference["hot_index"]] = True
    e_hot = (m[hot] * e[hot]).sum()
    e_cgs = units.to_quantity(e_hot, (1, 2, -2, 0, 0), system)
    assert e_cgs.to_value(u.erg) == pytest.approx(1e51, rel=1e-13)
    t_end = units.to_quantity(info.t_end, (0, 0, 1, 0, 0), system)
    assert t_end.to_value(u.yr) == pytest.approx(1e4, rel=1e-14)
    rho = units.to_quantity(m.sum() / np.prod(params.box), (1, -3, 0, 0, 0), system)
    n_h = (rho / (const.m_p + const.m_e)).to_value(u.cm**-3)
    assert n_h == pytest.approx(1.0, rel=1e-13)
    # background at T0 = 100 K: u0 = k T0 / ((gamma - 1) m_H)
    u0 = units.to_quantity(e[~hot][0], (0, 2, -2, 0, 0), system)
    want = const.k_B * 100 * u.K / ((2 / 3) * (const.m_p + const.m_e))
    assert u0.to_value(u.cm**2 / u.s**2) == pytest.approx(want.to_value(u.cm**2 / u.s**2),
                                                          rel=1e-13)
    # the box holds the shock at t_end with margin: side ~ 3 R(t_end)
    r_end = info.reference["R_end"]
    r_pc = units.to_quantity(r_end, (0, 1, 0, 0, 0), system).to_value(u.pc)
    assert r_pc == pytest.approx(13.39, rel=1e-3)
    side = params.box[0]
    assert 2.9 * r_end < side <= 3 * r_end + 1 and params.box == (side,) * 3
    assert info.reference["centre"] == (side / 2,) * 3
    assert state.n == 32**3 and (np.asarray(state.u) > 1).sum() == 32
    checks.check_particles(state.x, state.v, state.m, state.h, state.u, state.id,
                           params.box, 3)


def test_units_only_for_sedov_3d():
    with pytest.raises(ValueError, match="units='ism' is available for sedov_3d"):
        cases.build_ics("sod_1d", units="ism")


def test_to_code_round_trip():
    u = pytest.importorskip("astropy.units")
    system = units.ism()
    assert units.to_code(1 * u.pc, system) == pytest.approx(1.0, rel=1e-15)
    assert units.to_code(1 * u.km / u.s, system) == pytest.approx(1 / 977.792, rel=1e-5)
    assert units.exponents_of(u.erg) == (1.0, 2.0, -2.0, 0.0, 0.0)
    assert units.to_code(3.0, system) == 3.0
    q = units.to_quantity(2.0, (1, 2, -2, 0, 0), system)
    assert units.to_code(q, system) == pytest.approx(2.0, rel=1e-15)


# --------------------------------------------------------------------------- overrides


def test_overrides_n_and_params():
    state, params, info = cases.build_ics("sod_1d", n=200, eta=1.5, cfl=0.2, alpha=1.0,
                                          kernel="wendland_c2")
    assert state.n == 225 and info.size == "custom" and info.n == 200
    assert params.eta == 1.5 and params.cfl == 0.2 and params.alpha == 1.0
    assert params.kernel == "wendland_c2"
    np.testing.assert_allclose(np.asarray(state.h)[:200], 1.5 / 200, rtol=1e-15)


def test_sod_states_override():
    state, params, info = cases.build_ics("sod_1d", left=(2.0, 0.5, 3.0), right=(0.25, -0.1, 0.2),
                                          gamma=1.4)
    left = _sides(state)
    u, v = np.asarray(state.u), np.asarray(state.v)
    np.testing.assert_allclose(u[left], 3.0 / (0.4 * 2.0), rtol=1e-15)
    np.testing.assert_allclose(u[~left], 0.2 / (0.4 * 0.25), rtol=1e-15)
    assert np.all(v[left, 0] == 0.5) and np.all(v[~left, 0] == -0.1)
    m = np.asarray(state.m)
    assert m[left].sum() == pytest.approx(2.0) and m[~left].sum() == pytest.approx(0.25)
    assert info.reference["left"] == (2.0, 0.5, 3.0)


def test_sedov_e0_override():
    state, _, info = cases.build_ics("sedov_2d", E0=2.5)
    m, u = np.asarray(state.m), np.asarray(state.u)
    hot = u > 1
    assert (m[hot] * u[hot]).sum() == pytest.approx(2.5, rel=1e-14)
    assert info.reference["E0"] == 2.5


def test_gradient_flows_through_overrides():
    def hot_energy(e0):
        state, _, info = cases.build_ics("sedov_1d", E0=e0)
        return jnp.sum(state.m * state.u)

    assert float(jax.grad(hot_energy)(1.0)) == pytest.approx(1.0, rel=1e-12)

    def total_mass(rho_l):
        state, _, _ = cases.build_ics("sod_3d", left=(rho_l, 0.0, 1.0))
        return jnp.sum(state.m)  # rho_L x the left volume 0.25 + rho_R x 0.25

    assert float(jax.grad(total_mass)(1.0)) == pytest.approx(0.25, rel=1e-12)

    def u_left(gamma):
        state, _, _ = cases.build_ics("sod_1d", gamma=gamma)
        return state.u[0]  # P / ((gamma - 1) rho)

    assert float(jax.grad(u_left)(5 / 3)) == pytest.approx(-1 / (2 / 3) ** 2, rel=1e-12)

    def h_sum(eta):
        state, _, _ = cases.build_ics("sedov_1d", eta=eta)
        return jnp.sum(state.h)

    assert float(jax.grad(h_sum)(1.2)) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("kwargs,match", [
    (dict(n=100), "multiple of 8"),
    (dict(box=(1, 1, 1)), "box cannot be overridden"),
    (dict(dim=2), "dim cannot be overridden"),
    (dict(E0=1.0), "unknown override"),
    (dict(left=(1.0, 0.0)), "must be a state"),
    (dict(right=(0.0, 0.0, 0.1)), "right density is 0.0"),
    (dict(eta=-1.0), "eta is -1.0"),
    (dict(kernel="quartic"), "kernel is 'quartic'"),
], ids=["n_not_multiple", "box", "dim", "E0_for_sod", "short_state", "zero_density",
        "negative_eta", "bad_kernel"])
def test_bad_overrides_sod(kwargs, match):
    with pytest.raises(ValueError, match=match):
        cases.build_ics("sod_1d", **kwargs)


def test_bad_names():
    with pytest.raises(ValueError, match="case is 'noh_1d', must be one of sod_1d"):
        cases.build_ics("noh_1d")
    with pytest.raises(ValueError, match="size is 'huge'"):
        cases.build_ics("sod_1d", size="huge")
    with pytest.raises(ValueError, match="multiple of 16"):
        cases.build_ics("sod_2d", n=40)
    with pytest.raises(ValueError, match="E0 is -1.0"):
        cases.build_ics("sedov_3d", E0=-1.0)


def test_list_cases():
    rows = cases.list_cases()
    assert [r["name"] for r in rows] == list(cases.CASES)
    for r in rows:
        assert r["n_ci"] == EXPECTED_N[r["name"], "ci"]
        assert r["n_full"] == EXPECTED_N[r["name"], "full"]
        assert r["t_end"] == (0.2 if r["name"].startswith("sod") else 0.05)
        assert r["dim"] == int(r["name"][-2]) and r["description"]


def test_count_formula_without_building():
    assert cases.CASES["sod_3d"].n_particles(128) == 9 * 128**3 // 16
    assert cases.CASES["sedov_3d"].n_particles(128) == 128**3
    assert math.isclose(cases.SEDOV_XI0[3], 1.15166642, rel_tol=1e-8)
