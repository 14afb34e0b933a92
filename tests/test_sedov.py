"""Tests of the exact Sedov-Taylor solution in ``jaxsph.analytic``.

Reference numbers are tables computed with mpmath at 40 digits: Sedov constants,
post-shock states and profiles (Kamm & Timmes (2007)); and ``docs/cases.md``.
"""

import math

import numpy as np
import pytest

from jaxsph.analytic import sedov, sedov_alpha, sedov_xi0
from jaxsph.oracle.state import PARAM_DEFAULTS

# cases.md prints xi0 to 9 significant digits; the brief asks for 1e-8.
RTOL_XI0_CASES = 1e-8
# The mpmath Sedov table (Kamm & Timmes (2007)) gives alpha and xi0 to 14 digits, "believed good
# to >= 12 digits".
RTOL_XI0_TABLE = 1e-12
# The mpmath Sedov table (Kamm & Timmes (2007)): R, U_s, u2, p2 printed to 12 digits.
RTOL_SEDOV_SHOCK = 1e-11
# The mpmath Sedov profile table and p(0)/p2 (Kamm & Timmes (2007)): 10 digits.
RTOL_SEDOV_PROFILE = 1e-9
# Energy and swept mass recomputed from the returned profile by Gauss
# quadrature in r: the brief asks for 1e-6; the quadrature reaches ~1e-13.
RTOL_SEDOV_INTEGRAL = 1e-9
# Similarity ODE residuals by 4th-order differences with step 2e-4
# (truncation ~1e-12, round-off ~1e-12; the mpmath closed form finds < 1e-37).
ATOL_SEDOV_ODE = 1e-9
# xi0 either side of gamma = 2, where the closed-form exponents diverge.
RTOL_SEDOV_GAMMA2 = 1e-8

GAMMA_53 = PARAM_DEFAULTS["gamma"]

# --------------------------------------------------------------------------
# Sedov-Taylor blast
# --------------------------------------------------------------------------

DIMS = [pytest.param(d, id=f"dim={d}") for d in (1, 2, 3)]
SEDOV_GAMMAS = [
    pytest.param(1.4, id="gamma=1.4"),
    pytest.param(GAMMA_53, id="gamma=5/3"),
    pytest.param(2.0, id="gamma=2"),
    pytest.param(3.0, id="gamma=3"),
]


@pytest.mark.parametrize(
    "dim, xi0_cases, r_005",
    [
        pytest.param(1, 1.18370399, 0.16065, id="dim=1"),
        pytest.param(2, 1.15378709, 0.25799, id="dim=2"),
        pytest.param(3, 1.15166642, 0.34747, id="dim=3"),
    ],
)
def test_sedov_xi0_cases_md(dim, xi0_cases, r_005):
    """xi0 and R(0.05) for gamma = 5/3 match cases.md."""
    assert sedov_xi0(GAMMA_53, dim) == pytest.approx(xi0_cases, rel=RTOL_XI0_CASES)
    radius = sedov([0.0], 0.05, 1.0, 1.0, GAMMA_53, dim)["R_shock"]
    assert round(radius, 5) == r_005


@pytest.mark.parametrize(
    "gamma, dim, alpha, xi0",
    [
        pytest.param(GAMMA_53, 1, 0.60293523791994, 1.1837039890326, id="gamma=5/3-dim=1"),
        pytest.param(GAMMA_53, 2, 0.56428343689900, 1.1537870875108, id="gamma=5/3-dim=2"),
        pytest.param(GAMMA_53, 3, 0.49359014958257, 1.1516664179315, id="gamma=5/3-dim=3"),
        pytest.param(1.4, 1, 1.0774855847351, 0.97543015419252, id="gamma=7/5-dim=1"),
        pytest.param(1.4, 2, 0.98407401688004, 1.0040216061303, id="gamma=7/5-dim=2"),
        pytest.param(1.4, 3, 0.85107185475823, 1.0327774677614, id="gamma=7/5-dim=3"),
    ],
)
def test_sedov_constants_table(gamma, dim, alpha, xi0):
    """alpha and xi0 match the mpmath table (Kamm & Timmes (2007), 14 digits)."""
    assert sedov_alpha(gamma, dim) == pytest.approx(alpha, rel=RTOL_XI0_TABLE)
    assert sedov_xi0(gamma, dim) == pytest.approx(xi0, rel=RTOL_XI0_TABLE)


def test_sedov_half_line_convention():
    """1D E is over both sides: the half-line (Kamm-Timmes) xi0 is (alpha/2)^(-1/3)."""
    # The mpmath table's "1D half-line" columns (Kamm & Timmes (2007)).
    assert (sedov_alpha(GAMMA_53, 1) / 2.0) ** (-1.0 / 3.0) == pytest.approx(
        1.4913735726267, rel=RTOL_XI0_TABLE
    )
    assert (sedov_alpha(1.4, 1) / 2.0) ** (-1.0 / 3.0) == pytest.approx(
        1.2289649839694, rel=RTOL_XI0_TABLE
    )


@pytest.mark.parametrize(
    "dim, radius, shock_speed, v2, p2",
    [
        pytest.param(3, 0.347467912334, 2.77974329867, 2.084807474, 5.79522960488, id="dim=3"),
        pytest.param(2, 0.257994635924, 2.57994635924, 1.93495976943, 4.9920924124, id="dim=2"),
        pytest.param(1, 0.160653348033, 2.14204464044, 1.60653348033, 3.44126643124, id="dim=1"),
    ],
)
def test_sedov_post_shock_state(dim, radius, shock_speed, v2, p2):
    """R(0.05) and the post-shock state match the mpmath table (Kamm & Timmes (2007))."""
    gamma, t, rho0 = GAMMA_53, 0.05, 1.0
    sol = sedov([0.0], t, 1.0, rho0, gamma, dim)
    r_shock = sol["R_shock"]
    assert r_shock == pytest.approx(radius, rel=RTOL_SEDOV_SHOCK)
    at = sedov(
        np.array([r_shock, r_shock * (1.0 - 1e-12), r_shock * (1.0 + 1e-12)]),
        t,
        1.0,
        rho0,
        gamma,
        dim,
    )
    jump = (gamma + 1.0) / (gamma - 1.0) * rho0
    # Shock speed = 2 R/((d+2) t); the velocity check below tests it.
    assert 2.0 * r_shock / ((dim + 2) * t) == pytest.approx(shock_speed, rel=RTOL_SEDOV_SHOCK)
    np.testing.assert_allclose(at["rho"][:2], jump, rtol=1e-10)
    np.testing.assert_allclose(at["v"][:2], v2, rtol=RTOL_SEDOV_SHOCK)
    np.testing.assert_allclose(at["pressure"][:2], p2, rtol=RTOL_SEDOV_SHOCK)
    # Just outside: the cold ambient gas.
    assert (at["rho"][2], at["v"][2], at["pressure"][2], at["u"][2]) == (rho0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "gamma, rows, p_centre",
    [
        pytest.param(
            GAMMA_53,
            [
                (0.99, 0.8886847991, 0.9801787158, 0.925101987),
                (0.95, 0.5747126463, 0.9047933363, 0.7055191286),
                (0.90, 0.3562839514, 0.8202787664, 0.5446610891),
                (0.80, 0.1578155986, 0.6827706653, 0.3962036456),
                (0.70, 0.07561194811, 0.5758065032, 0.3402261143),
                (0.50, 0.0153108154, 0.4012672995, 0.3097688432),
                (0.30, 0.001521892055, 0.240027474, 0.3063233245),
            ],
            0.3061952132,
            id="gamma=5/3",
        ),
        pytest.param(
            1.4,
            [
                (0.99, 0.8178120488, 0.9787256721, 0.8997151895),
                (0.95, 0.4105785428, 0.9015845748, 0.6510388934),
                (0.90, 0.2053661606, 0.8218095899, 0.5077108246),
                (0.80, 0.06544774912, 0.7004305028, 0.4045332762),
                (0.70, 0.02210226664, 0.6036178752, 0.3758322198),
                (0.50, 0.001718522927, 0.4286770536, 0.3658782426),
                (0.30, 3.721607714e-5, 0.2571433518, 0.3654663164),
            ],
            0.3654630784,
            id="gamma=7/5",
        ),
    ],
)
def test_sedov_profile_table_3d(gamma, rows, p_centre):
    """3D profiles at r/R and p(0)/p2 match the mpmath table (Kamm & Timmes (2007))."""
    dim, t, rho0 = 3, 1.0, 1.0
    e_blast = sedov_alpha(gamma, dim)  # so that R(t = 1) = 1
    lam = np.array([row[0] for row in rows])
    sol = sedov(np.concatenate([lam, [0.0]]), t, e_blast, rho0, gamma, dim)
    assert sol["R_shock"] == pytest.approx(1.0, rel=1e-14)
    shock_speed = 2.0 / (dim + 2)
    rho2 = (gamma + 1.0) / (gamma - 1.0)
    v2 = 2.0 * shock_speed / (gamma + 1.0)
    p2 = 2.0 * shock_speed**2 / (gamma + 1.0)
    np.testing.assert_allclose(
        sol["rho"][:-1] / rho2, [row[1] for row in rows], rtol=RTOL_SEDOV_PROFILE
    )
    np.testing.assert_allclose(
        sol["v"][:-1] / v2, [row[2] for row in rows], rtol=RTOL_SEDOV_PROFILE
    )
    np.testing.assert_allclose(
        sol["pressure"][:-1] / p2, [row[3] for row in rows], rtol=RTOL_SEDOV_PROFILE
    )
    assert sol["pressure"][-1] / p2 == pytest.approx(p_centre, rel=RTOL_SEDOV_PROFILE)
    assert sol["rho"][-1] == 0.0 and sol["v"][-1] == 0.0 and sol["u"][-1] == np.inf
    # Tiny radii are resolved (no cancellation near the centre) and approach
    # the centre values.
    tiny = sedov(np.array([1e-12, 1e-100]), t, e_blast, rho0, gamma, dim)
    np.testing.assert_allclose(tiny["pressure"] / p2, p_centre, rtol=RTOL_SEDOV_PROFILE)
    assert np.all(tiny["rho"] < 1e-20) and np.all(np.isfinite(tiny["u"]) | (tiny["rho"] == 0.0))


@pytest.mark.parametrize(
    "dim, p_centre",
    [
        pytest.param(1, (0.3531952866, 0.3900157168), id="dim=1"),
        pytest.param(2, (0.3215020576, 0.3729196807), id="dim=2"),
    ],
)
def test_sedov_central_pressure(dim, p_centre):
    """p(0)/p2 in 1D and 2D match the mpmath table (Kamm & Timmes (2007))."""
    for gamma, expected in zip((GAMMA_53, 1.4), p_centre, strict=True):
        sol = sedov([0.0], 1.0, sedov_alpha(gamma, dim), 1.0, gamma, dim)
        p2 = 2.0 * (2.0 / (dim + 2)) ** 2 / (gamma + 1.0)
        assert sol["pressure"][0] / p2 == pytest.approx(expected, rel=RTOL_SEDOV_PROFILE)


def _radial_quadrature(radius, n_panels=400, order=16):
    """Return Gauss nodes and weights on [0, radius], panels packed at both ends."""
    nodes, weights = np.polynomial.legendre.leggauss(order)
    s = np.linspace(0.0, 1.0, n_panels + 1)
    edges = radius * (3.0 * s**2 - 2.0 * s**3)
    a, b = edges[:-1, None], edges[1:, None]
    r = (0.5 * (b - a) * nodes + 0.5 * (a + b)).ravel()
    w = (0.5 * (b - a) * weights).ravel()
    return r, w


@pytest.mark.parametrize("gamma", SEDOV_GAMMAS)
@pytest.mark.parametrize("dim", DIMS)
def test_sedov_energy_and_mass(dim, gamma):
    """The returned profile carries energy E and the swept-up mass."""
    t, e_blast, rho0 = 0.05, 2.5, 1.3
    radius = sedov([0.0], t, e_blast, rho0, gamma, dim)["R_shock"]
    r, w = _radial_quadrature(radius)
    sol = sedov(r, t, e_blast, rho0, gamma, dim)
    # Surface factors; in 1D both sides of the plane (Kamm & Timmes (2007)).
    sigma = {1: 2.0, 2: 2.0 * math.pi, 3: 4.0 * math.pi}[dim]
    shell = w * sigma * r ** (dim - 1)
    energy = np.sum(shell * (0.5 * sol["rho"] * sol["v"] ** 2 + sol["pressure"] / (gamma - 1.0)))
    mass = np.sum(shell * sol["rho"])
    assert energy == pytest.approx(e_blast, rel=RTOL_SEDOV_INTEGRAL)
    assert mass == pytest.approx(rho0 * sigma * radius**dim / dim, rel=RTOL_SEDOV_INTEGRAL)
    np.testing.assert_allclose(sol["u"], sol["pressure"] / ((gamma - 1.0) * sol["rho"]), rtol=1e-13)


@pytest.mark.parametrize("gamma", SEDOV_GAMMAS)
@pytest.mark.parametrize("dim", DIMS)
def test_sedov_similarity_odes(dim, gamma):
    """Profiles satisfy the similarity ODEs of Kamm & Timmes (2007)."""
    e_blast = sedov_alpha(gamma, dim)  # R(t = 1) = 1, shock speed 2/(d+2)
    shock_speed = 2.0 / (dim + 2)
    rho2 = (gamma + 1.0) / (gamma - 1.0)
    v2 = 2.0 * shock_speed / (gamma + 1.0)
    p2 = 2.0 * shock_speed**2 / (gamma + 1.0)
    lam = np.linspace(0.4, 0.95, 12)
    step = 2e-4
    offsets = np.array([-2.0, -1.0, 0.0, 1.0, 2.0]) * step
    sol = sedov((lam[:, None] + offsets).ravel(), 1.0, e_blast, 1.0, gamma, dim)
    f = (sol["v"] / v2).reshape(lam.size, 5)
    g = (sol["rho"] / rho2).reshape(lam.size, 5)
    h = (sol["pressure"] / p2).reshape(lam.size, 5)
    ln_entropy = np.log(h) - gamma * np.log(g)

    def deriv(q):
        return (q[:, 0] - 8.0 * q[:, 1] + 8.0 * q[:, 3] - q[:, 4]) / (12.0 * step)

    c = 2.0 / (gamma + 1.0)
    f0, g0 = f[:, 2], g[:, 2]
    continuity = -lam * deriv(g) + c * (deriv(g * f) + (dim - 1) * g0 * f0 / lam)
    momentum = (
        c * (-0.5 * dim * f0 - lam * deriv(f))
        + c * c * f0 * deriv(f)
        + 2.0 * (gamma - 1.0) / (gamma + 1.0) ** 2 * deriv(h) / g0
    )
    # -j S + (c f - lam) S' = 0, divided by S = h g^-gamma.
    entropy_eq = -dim + (c * f0 - lam) * deriv(ln_entropy)
    for name, resid in (
        ("continuity", continuity / g0),
        ("momentum", momentum),
        ("entropy", entropy_eq),
    ):
        assert np.max(np.abs(resid)) <= ATOL_SEDOV_ODE, name


@pytest.mark.parametrize(
    "dim, xi0",
    [
        # mpmath, 60 digits, closed form of Kamm & Timmes (2007) at
        # gamma = 2 -+ 1e-20 (both sides agree to 20 digits).
        pytest.param(1, 1.3975750658150937002, id="dim=1"),
        pytest.param(2, 1.2983270494675300455, id="dim=2"),
        pytest.param(3, 1.2623287676160040347, id="dim=3"),
    ],
)
def test_sedov_gamma_two(dim, xi0):
    """gamma = 2, where the textbook exponents divide by 2 - gamma, is regular."""
    assert sedov_xi0(2.0, dim) == pytest.approx(xi0, rel=RTOL_XI0_TABLE)
    for gamma in (2.0 - 1e-9, 2.0 + 1e-9):
        assert sedov_xi0(gamma, dim) == pytest.approx(xi0, rel=RTOL_SEDOV_GAMMA2)


def test_sedov_ambient_and_t0():
    """Outside R and at t = 0 the ambient state comes back."""
    gamma, rho0 = GAMMA_53, 2.0
    sol = sedov(np.array([0.0, 0.5, 3.0]), 0.0, 1.0, rho0, gamma, 3, p_ambient=1e-6)
    assert sol["R_shock"] == 0.0
    np.testing.assert_array_equal(sol["rho"], rho0)
    np.testing.assert_array_equal(sol["v"], 0.0)
    np.testing.assert_array_equal(sol["pressure"], 1e-6)
    np.testing.assert_allclose(sol["u"], 1e-6 / ((gamma - 1.0) * rho0), rtol=1e-15)
    out = sedov(np.array([[0.9, 1.0], [2.0, 5.0]]), 0.05, 1.0, rho0, gamma, 2)
    assert out["rho"].shape == (2, 2)
    np.testing.assert_array_equal(out["rho"], rho0)
    np.testing.assert_array_equal(out["pressure"], 0.0)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        pytest.param({"r": [-0.1, 0.2]}, "r", id="r<0"),
        pytest.param({"r": [math.nan]}, "r", id="r=nan"),
        pytest.param({"t": -1.0}, "t", id="t<0"),
        pytest.param({"E": 0.0}, "E", id="E=0"),
        pytest.param({"E": -1.0}, "E", id="E<0"),
        pytest.param({"rho0": 0.0}, "rho0", id="rho0=0"),
        pytest.param({"gamma": 1.0}, "gamma", id="gamma=1"),
        pytest.param({"gamma": 7.0}, "gamma", id="gamma=7-dim=3"),
        pytest.param({"dim": 0}, "dim", id="dim=0"),
        pytest.param({"dim": 4}, "dim", id="dim=4"),
        pytest.param({"dim": 2.0}, "dim", id="dim=2.0"),
        pytest.param({"dim": True}, "dim", id="dim=True"),
        pytest.param({"p_ambient": -1e-6}, "p_ambient", id="p_ambient<0"),
    ],
)
def test_sedov_bad_inputs(kwargs, name):
    """Invalid input raises ValueError naming the argument."""
    args = {"r": [0.1], "t": 0.05, "E": 1.0, "rho0": 1.0, "gamma": GAMMA_53, "dim": 3}
    extra = {}
    if "p_ambient" in kwargs:
        extra["p_ambient"] = kwargs.pop("p_ambient")
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        sedov(args["r"], args["t"], args["E"], args["rho0"], args["gamma"], args["dim"], **extra)
    if name in ("gamma", "dim"):
        with pytest.raises(ValueError, match=name):
            sedov_xi0(args["gamma"], args["dim"])
