"""Tests of the exact Riemann solution in ``jaxsph.analytic`` (star states, sampling).

Reference numbers are tables computed with mpmath at 40 digits: Riemann star
states and wave speeds (Toro (2009), ch. 4); and ``docs/cases.md``.
"""

import math

import numpy as np
import pytest

from jaxsph.analytic import riemann, sod_periodic, star_state
from jaxsph.oracle.state import PARAM_DEFAULTS

# The Riemann reference (Toro (2009), ch. 4) asks for star values to about 1e-13; the tables
# have 17-20 digits, so 1e-12 leaves room for the last ulps of float64.
RTOL_STAR = 1e-12
# Some section 1.3 variants and the section 1.4 wave speeds are printed with
# 17 significant digits (rounding <= 5e-17), the t = 0.2 positions with 12.
RTOL_POSITION = 1e-10
# Mirror symmetry holds by construction (the right half is sampled as the
# left half of the mirrored problem); allow a few ulps.
RTOL_MIRROR = 1e-14
# Rankine-Hugoniot fluxes across a sampled shock: round-off only.
RTOL_RANKINE_HUGONIOT = 1e-12
# Offset either side of a wave for continuity checks, and the jump allowed
# there (the fan gradient is O(1) in ray speed, so the jump is O(offset)).
CONTINUITY_OFFSET = 1e-9
RTOL_CONTINUITY = 1e-7
# Riemann invariants and characteristic speeds inside fans: round-off.
RTOL_FAN = 1e-12

GAMMA_53 = PARAM_DEFAULTS["gamma"]

# (id, left (rho, v, P), right (rho, v, P), gamma,
#  (p*, v*, rho*L, rho*R), wave types, {speed key: value}).
STAR_CASES = [
    (
        "sod_gamma=1.4",
        (1.0, 0.0, 1.0),
        (0.125, 0.0, 0.1),
        1.4,
        (
            0.30313017805064682386,
            0.92745262004894994908,
            0.42631942817849519385,
            0.26557371170530706471,
        ),
        ("rarefaction", "shock"),
        {
            "speed_right_head": 1.7521557320301781637,
            "speed_left_head": -1.1832159566199232085,
            "speed_left_tail": -0.070272812561183269615,
        },
    ),
    (
        "sod_gamma=5/3",
        (1.0, 0.0, 1.0),
        (0.125, 0.0, 0.1),
        GAMMA_53,
        (
            0.29394518766601782994,
            0.84119485216880840601,
            0.4796890587209174747,
            0.22980574931194700901,
        ),
        ("rarefaction", "shock"),
        {
            "speed_right_head": 1.8444733670538202848,
            "speed_left_head": -1.2909944487358056284,
            "speed_left_tail": -0.16940131251072775371,
        },
    ),
    (
        "sod2d_gamma=5/3",
        (1.0, 0.0, 1.0),
        (0.140625, 0.0, 0.1),
        GAMMA_53,
        (0.30386950683006061, 0.82099371562577354, 0.48934175205675494, 0.26281732025162458),
        ("rarefaction", "shock"),
        {
            "speed_right_head": 1.7658341198519093,
            "speed_left_tail": -0.19633616123477425,
            "speed_left_head": -1.2909944487358056,
        },
    ),
    (
        "spheral_gamma=5/3",
        (1.0, 0.0, 1.0),
        (0.25, 0.0, 0.1795),
        GAMMA_53,
        (0.42173481430856276, 0.61421476682033955, 0.59569461227287549, 0.40940208937255164),
        ("rarefaction", "shock"),
        {"speed_right_head": 1.5775251745415459, "speed_left_tail": -0.47204142630868622},
    ),
    (
        "pysph_gamma=1.4",
        (1.0, 0.0, 1.0),
        (0.25, 0.0, 0.1795),
        1.4,
        (0.42934611966281511, 0.67310273205429991, 0.54666299072004718, 0.45732794774180236),
        ("rarefaction", "shock"),
        {"speed_right_head": 1.4847428647350061, "speed_left_tail": -0.37549267815476331},
    ),
    (
        "rhoR=0.25_pR=0.1_gamma=5/3",
        (1.0, 0.0, 1.0),
        (0.25, 0.0, 0.1),
        GAMMA_53,
        (
            0.35722590916596738317,
            0.72063487698603931935,
            0.53921972443341440949,
            0.50477130343699295006,
        ),
        ("rarefaction", "shock"),
        {"speed_right_head": 1.4277738554191601075},
    ),
    (
        "rhoR=0.25_pR=0.1_gamma=1.4",
        (1.0, 0.0, 1.0),
        (0.25, 0.0, 0.1),
        1.4,
        (
            0.36759162181410436577,
            0.78813436118194331529,
            0.48926805416309509736,
            0.59569287261965694554,
        ),
        ("rarefaction", "shock"),
        {"speed_right_head": 1.3581015369653702574},
    ),
    (
        "toro1mod",
        (1.0, 0.75, 1.0),
        (0.125, 0.0, 0.1),
        1.4,
        (
            0.46629356683985560865,
            1.3609055190925575954,
            0.57986668748032415155,
            0.33970023490190745364,
        ),
        ("rarefaction", "shock"),
        {},
    ),
    (
        "toro2_123",
        (1.0, -2.0, 0.4),
        (1.0, 2.0, 0.4),
        1.4,
        (0.001893873420054762991, 0.0, 0.021852118206812830927, 0.021852118206812830927),
        ("rarefaction", "rarefaction"),
        {
            "speed_left_head": -2.7483314773547882771,
            "speed_right_head": 2.7483314773547882771,
            "speed_left_tail": -0.34833147735478827712,
            "speed_right_tail": 0.34833147735478827712,
        },
    ),
    (
        "toro3",
        (1.0, 0.0, 1000.0),
        (1.0, 0.0, 0.01),
        1.4,
        (
            460.89378749138354219,
            19.597451388723052441,
            0.57506229847655548877,
            5.9992407047962339556,
        ),
        ("rarefaction", "shock"),
        {
            "speed_left_head": -37.416573867739413856,
            "speed_left_tail": -13.899632201271750926,
            "speed_right_head": 23.51753696690323586,
        },
    ),
    (
        "toro4",
        (1.0, 0.0, 0.01),
        (1.0, 0.0, 100.0),
        1.4,
        (
            46.095044248867966465,
            -6.1963282497870359484,
            5.9924168635152248963,
            0.5751127897824122997,
        ),
        ("shock", "rarefaction"),
        {
            "speed_left_head": -7.4374762586943132882,
            "speed_right_head": 11.832159566199232085,
            "speed_right_tail": 4.396565666454788947,
        },
    ),
    (
        "toro5",
        (5.99924, 19.5975, 460.894),
        (5.99242, -6.19633, 46.0950),
        1.4,
        (
            1691.6469553991260513,
            8.6897744116323805623,
            14.282349951978401608,
            31.042601641619876493,
        ),
        ("shock", "shock"),
        {"speed_left_head": 0.78959391926443518171, "speed_right_head": 12.250778123084339668},
    ),
]
STAR_IDS = [c[0] for c in STAR_CASES]
STAR_PARAMS = [pytest.param(*c[1:], id=c[0]) for c in STAR_CASES]

# Vacuum-generating problems (pressure positivity condition violated,
# Toro eq. 4.40): symmetric and a moving, asymmetric one.
VACUUM_CASES = [
    pytest.param((1.0, -4.0, 0.4), (1.0, 4.0, 0.4), 1.4, id="vacuum_symmetric"),
    pytest.param((1.0, -3.0, 0.4), (0.5, 5.0, 0.2), GAMMA_53, id="vacuum_moving"),
]


def _mirror(state):
    """Return the state seen in the mirror ``x -> -x``."""
    rho, v, p = state
    return (rho, -v, p)


def _sound_speed(sol, gamma):
    """Return the sound speed of a sampled solution."""
    return np.sqrt(gamma * sol["pressure"] / sol["rho"])


# --------------------------------------------------------------------------
# Riemann problem
# --------------------------------------------------------------------------


@pytest.mark.parametrize("left, right, gamma, expected, waves, speeds", STAR_PARAMS)
def test_star_state_tabulated(left, right, gamma, expected, waves, speeds):
    """Star states and wave speeds match the mpmath tables (Toro (2009), ch. 4)."""
    s = star_state(left, right, gamma)
    p_star, v_star, rho_l, rho_r = expected
    scale_v = max(abs(left[1]), abs(right[1]), math.sqrt(gamma * max(left[2], right[2])))
    assert s["p_star"] == pytest.approx(p_star, rel=RTOL_STAR)
    assert s["v_star"] == pytest.approx(v_star, rel=RTOL_STAR, abs=RTOL_STAR * scale_v)
    assert s["rho_star_left"] == pytest.approx(rho_l, rel=RTOL_STAR)
    assert s["rho_star_right"] == pytest.approx(rho_r, rel=RTOL_STAR)
    assert (s["wave_left"], s["wave_right"]) == waves
    assert not s["vacuum"]
    for key, value in speeds.items():
        assert s[key] == pytest.approx(value, rel=RTOL_STAR), key
    for side in ("left", "right"):
        if s[f"wave_{side}"] == "shock":
            assert s[f"speed_{side}_tail"] == s[f"speed_{side}_head"]
            assert s[f"shock_speed_{side}"] == s[f"speed_{side}_head"]
        else:
            assert math.isnan(s[f"shock_speed_{side}"])


def test_star_state_cases_md_sod():
    """The cases.md Sod star state (17 digits) is reproduced."""
    s = star_state((1.0, 0.0, 1.0), (0.125, 0.0, 0.1), GAMMA_53)
    assert s["p_star"] == pytest.approx(0.29394518766601783, rel=RTOL_STAR)
    assert s["v_star"] == pytest.approx(0.84119485216880841, rel=RTOL_STAR)
    assert s["rho_star_left"] == pytest.approx(0.47968905872091747, rel=RTOL_STAR)
    assert s["rho_star_right"] == pytest.approx(0.22980574931194701, rel=RTOL_STAR)
    assert s["shock_speed_right"] == pytest.approx(1.84447336705382028, rel=RTOL_STAR)


@pytest.mark.parametrize(
    "gamma, e_star, positions",
    [
        pytest.param(
            1.4,
            (1.7776000694233526478, 2.8535408879909597374),
            (-0.236643191324, -0.0140545625122, 0.18549052401, 0.350431146406),
            id="gamma=1.4",
        ),
        pytest.param(
            GAMMA_53,
            (0.91917414725848935218, 1.9186542670022945552),
            (-0.258198889747, -0.0338802625021, 0.168238970434, 0.368894673411),
            id="gamma=5/3",
        ),
    ],
)
def test_sod_profile_sampling(gamma, e_star, positions):
    """Sampled Sod profiles at t = 0.2: wave positions and star energies."""
    left, right, t = (1.0, 0.0, 1.0), (0.125, 0.0, 0.1), 0.2
    s = star_state(left, right, gamma)
    head, tail, contact, shock = positions
    assert s["speed_left_head"] * t == pytest.approx(head, rel=RTOL_POSITION)
    assert s["speed_left_tail"] * t == pytest.approx(tail, rel=RTOL_POSITION)
    assert s["v_star"] * t == pytest.approx(contact, rel=RTOL_POSITION)
    assert s["shock_speed_right"] * t == pytest.approx(shock, rel=RTOL_POSITION)
    # Points between the waves, with x0 = 0.5 to exercise the offset.
    x0 = 0.5
    x = x0 + np.array([head - 0.01, 0.5 * (tail + contact), 0.5 * (contact + shock), shock + 0.01])
    sol = riemann(x, t, left, right, gamma, x0=x0)
    np.testing.assert_array_equal(sol["rho"][[0, 3]], [1.0, 0.125])
    np.testing.assert_allclose(
        sol["rho"][1:3], [s["rho_star_left"], s["rho_star_right"]], rtol=RTOL_STAR
    )
    np.testing.assert_allclose(sol["pressure"][1:3], s["p_star"], rtol=RTOL_STAR)
    np.testing.assert_allclose(sol["v"][1:3], s["v_star"], rtol=RTOL_STAR)
    np.testing.assert_allclose(sol["u"][1:3], e_star, rtol=RTOL_STAR)


@pytest.mark.parametrize("left, right, gamma, expected, waves, speeds", STAR_PARAMS)
def test_mirror_symmetry(left, right, gamma, expected, waves, speeds):
    """Swapping L and R (v -> -v) and x -> -x mirrors the solution."""
    s = star_state(left, right, gamma)
    m = star_state(_mirror(right), _mirror(left), gamma)
    assert m["p_star"] == pytest.approx(s["p_star"], rel=RTOL_MIRROR)
    assert m["v_star"] == pytest.approx(-s["v_star"], rel=RTOL_MIRROR, abs=1e-300)
    assert m["rho_star_left"] == pytest.approx(s["rho_star_right"], rel=RTOL_MIRROR)
    spread = max(abs(s["speed_left_head"]), abs(s["speed_right_head"]))
    rng = np.random.default_rng(12345)
    x = rng.uniform(-1.2 * spread, 1.2 * spread, 2000)
    t = 0.7
    a = riemann(x, t, left, right, gamma)
    b = riemann(-x, t, _mirror(right), _mirror(left), gamma)
    for key, sign in (("rho", 1.0), ("v", -1.0), ("pressure", 1.0), ("u", 1.0)):
        np.testing.assert_allclose(
            a[key], sign * b[key], rtol=RTOL_MIRROR, atol=1e-300, err_msg=key
        )


RAREFACTION_CASES = [p for p in STAR_PARAMS if "rarefaction" in p.values[4]]


@pytest.mark.parametrize(
    "left, right, gamma, expected, waves, speeds",
    RAREFACTION_CASES,
    ids=[p.id for p in RAREFACTION_CASES],
)
def test_rarefaction_continuity_and_fan(left, right, gamma, expected, waves, speeds):
    """rho, v, P are continuous at fan heads and tails; fans are exact."""
    s = star_state(left, right, gamma)
    t = 1.0
    for side, sign, state in (("left", -1.0, left), ("right", 1.0, right)):
        if s[f"wave_{side}"] != "rarefaction":
            continue
        for edge in ("head", "tail"):
            speed = s[f"speed_{side}_{edge}"]
            offset = CONTINUITY_OFFSET * max(1.0, abs(speed))
            sol = riemann(np.array([speed - offset, speed + offset]), t, left, right, gamma)
            for key in ("rho", "v", "pressure"):
                scale = max(
                    abs(sol[key]).max(), abs(s["v_star"]), math.sqrt(gamma * state[2] / state[0])
                )
                assert abs(sol[key][1] - sol[key][0]) <= RTOL_CONTINUITY * scale, (side, edge, key)
        # Inside the fan: the ray is a characteristic, S = v -+ a, and the
        # Riemann invariant v +- 2a/(gamma - 1) keeps its upstream value.
        lo, hi = sorted((s[f"speed_{side}_head"], s[f"speed_{side}_tail"]))
        ray = np.linspace(lo, hi, 41)[1:-1]
        sol = riemann(ray * t, t, left, right, gamma)
        a = _sound_speed(sol, gamma)
        a_k = math.sqrt(gamma * state[2] / state[0])
        np.testing.assert_allclose(sol["v"] + sign * a, ray, rtol=RTOL_FAN, atol=RTOL_FAN * a_k)
        invariant = sol["v"] - sign * 2.0 * a / (gamma - 1.0)
        np.testing.assert_allclose(
            invariant, state[1] - sign * 2.0 * a_k / (gamma - 1.0), rtol=RTOL_FAN
        )


@pytest.mark.parametrize("left, right, gamma, expected, waves, speeds", STAR_PARAMS)
def test_contact_and_shocks(left, right, gamma, expected, waves, speeds):
    """Contact: density jump only; shocks: Rankine-Hugoniot fluxes balance."""
    s = star_state(left, right, gamma)
    t = 1.0
    eps = CONTINUITY_OFFSET * max(1.0, abs(s["v_star"]))
    sol = riemann(np.array([s["v_star"] - eps, s["v_star"] + eps]), t, left, right, gamma)
    np.testing.assert_allclose(sol["pressure"], s["p_star"], rtol=RTOL_STAR)
    np.testing.assert_allclose(sol["v"], s["v_star"], rtol=RTOL_STAR, atol=RTOL_STAR)
    np.testing.assert_allclose(
        sol["rho"], [s["rho_star_left"], s["rho_star_right"]], rtol=RTOL_STAR
    )
    for side, state in (("left", left), ("right", right)):
        if s[f"wave_{side}"] != "shock":
            continue
        speed = s[f"shock_speed_{side}"]
        rho0, v0, p0 = state
        rho1, v1, p1 = s[f"rho_star_{side}"], s["v_star"], s["p_star"]
        w0, w1 = v0 - speed, v1 - speed
        e0 = p0 / ((gamma - 1.0) * rho0) + 0.5 * w0 * w0
        e1 = p1 / ((gamma - 1.0) * rho1) + 0.5 * w1 * w1
        assert rho1 * w1 == pytest.approx(rho0 * w0, rel=RTOL_RANKINE_HUGONIOT)
        assert rho1 * w1 * w1 + p1 == pytest.approx(rho0 * w0 * w0 + p0, rel=RTOL_RANKINE_HUGONIOT)
        assert (e1 + p1 / rho1) == pytest.approx(e0 + p0 / rho0, rel=RTOL_RANKINE_HUGONIOT)


@pytest.mark.parametrize("x0", [pytest.param(0.0, id="x0=0"), pytest.param(0.3, id="x0=0.3")])
def test_t0_returns_initial_states(x0):
    """At t = 0 the initial states come back, the right one from x0 on."""
    left, right, gamma = (1.0, 0.75, 1.0), (0.125, -0.2, 0.1), 1.4
    x = x0 + np.array([-1.0, -1e-12, 0.0, 1e-12, 1.0])
    sol = riemann(x, 0.0, left, right, gamma, x0=x0)
    is_left = np.array([True, True, False, False, False])
    for i, key in enumerate(("rho", "v", "pressure")):
        np.testing.assert_array_equal(sol[key], np.where(is_left, left[i], right[i]))
    np.testing.assert_allclose(
        sol["u"], np.where(is_left, 1.0 / (0.4 * 1.0), 0.1 / (0.4 * 0.125)), rtol=RTOL_STAR
    )


def test_output_shapes_and_dtype():
    """Outputs are float64 and shaped like x (scalars give 0-d arrays)."""
    left, right = (1.0, 0.0, 1.0), (0.125, 0.0, 0.1)
    x = np.linspace(-0.5, 0.5, 12).reshape(3, 4)
    sol = riemann(x, 0.2, left, right, 1.4)
    for key in ("rho", "v", "pressure", "u"):
        assert sol[key].shape == (3, 4)
        assert sol[key].dtype == np.float64
    assert riemann(0.1, 0.2, left, right, 1.4)["rho"].shape == ()


@pytest.mark.parametrize("left, right, gamma", VACUUM_CASES)
def test_vacuum_generation(left, right, gamma):
    """Vacuum: p* = 0, vacuum between the fronts, exact fans up to them."""
    s = star_state(left, right, gamma)
    a_l = math.sqrt(gamma * left[2] / left[0])
    a_r = math.sqrt(gamma * right[2] / right[0])
    assert s["vacuum"]
    assert s["p_star"] == 0.0 and s["rho_star_left"] == 0.0 and s["rho_star_right"] == 0.0
    assert math.isnan(s["v_star"])
    front_l = left[1] + 2.0 * a_l / (gamma - 1.0)
    front_r = right[1] - 2.0 * a_r / (gamma - 1.0)
    assert s["speed_left_tail"] == pytest.approx(front_l, rel=RTOL_STAR)
    assert s["speed_right_tail"] == pytest.approx(front_r, rel=RTOL_STAR)
    assert s["speed_left_head"] == pytest.approx(left[1] - a_l, rel=RTOL_STAR)
    assert s["speed_right_head"] == pytest.approx(right[1] + a_r, rel=RTOL_STAR)
    t = 0.5
    gap = np.linspace(front_l, front_r, 9) * t
    sol = riemann(gap, t, left, right, gamma)
    np.testing.assert_array_equal(sol["rho"], 0.0)
    np.testing.assert_array_equal(sol["pressure"], 0.0)
    np.testing.assert_array_equal(sol["u"], 0.0)
    np.testing.assert_allclose(sol["v"], gap / t, rtol=RTOL_FAN)
    # The fans: characteristic rays and Riemann invariants (this catches the
    # 2/(gamma-1) for (gamma-1)/2 slip of SWIFT's vacuum branches,
    # Toro (2009), section 4.6).
    for sign, state, head, front in (
        (-1.0, left, s["speed_left_head"], front_l),
        (1.0, right, s["speed_right_head"], front_r),
    ):
        lo, hi = sorted((head, front))
        ray = np.linspace(lo, hi, 41)[1:-1]
        fan = riemann(ray * t, t, left, right, gamma)
        a = _sound_speed(fan, gamma)
        a_k = math.sqrt(gamma * state[2] / state[0])
        np.testing.assert_allclose(fan["v"] + sign * a, ray, rtol=RTOL_FAN, atol=RTOL_FAN * a_k)
        np.testing.assert_allclose(
            fan["v"] - sign * 2.0 * a / (gamma - 1.0),
            state[1] - sign * 2.0 * a_k / (gamma - 1.0),
            rtol=RTOL_FAN,
        )
        # Density falls continuously to zero at the vacuum front.
        offset = CONTINUITY_OFFSET * max(1.0, abs(front))
        edge = riemann(np.array([front - sign * offset]) * t, t, left, right, gamma)
        assert edge["rho"][0] <= 1e-6 * state[0]


def test_vacuum_threshold():
    """Just below the positivity limit a tiny p* appears; at it, vacuum."""
    gamma = 1.4
    a = math.sqrt(1.4)
    du_crit = 4.0 * a / (gamma - 1.0)
    at = star_state((1.0, -0.5 * du_crit, 1.0), (1.0, 0.5 * du_crit, 1.0), gamma)
    assert at["vacuum"]
    near = star_state((1.0, -0.49 * du_crit, 1.0), (1.0, 0.49 * du_crit, 1.0), gamma)
    assert not near["vacuum"]
    assert 0.0 < near["p_star"] < 1e-3


@pytest.mark.parametrize(
    "gamma, fraction",
    [
        pytest.param(1.4, 0.5, id="gamma=1.4"),
        pytest.param(1.001, 0.99, id="gamma=1.001"),
        pytest.param(1.001, 0.9995, id="gamma=1.001-underflow"),
    ],
)
def test_symmetric_two_rarefactions(gamma, fraction):
    """Symmetric expansion: (p*/p)^z = a*/a = 1 - du/du_crit exactly.

    With ``du = fraction * du_crit`` and gamma near 1, ``p*`` falls far below
    the float64 range (``0.0005^2000`` of ``P``); the log-space solve must
    still give the exact star sound speed and fan tails.
    """
    a = math.sqrt(gamma)
    du = fraction * 4.0 * a / (gamma - 1.0)
    left, right = (1.0, -0.5 * du, 1.0), (1.0, 0.5 * du, 1.0)
    s = star_state(left, right, gamma)
    assert not s["vacuum"]
    assert s["v_star"] == 0.0
    ratio = 1.0 - fraction
    assert s["a_star_left"] == pytest.approx(a * ratio, rel=1e-10)
    assert s["speed_left_tail"] == pytest.approx(-a * ratio, rel=1e-10)
    z = (gamma - 1.0) / (2.0 * gamma)
    p_star = math.exp(math.log(ratio) / z)  # underflows to 0 in the last case
    assert s["p_star"] == pytest.approx(p_star, rel=1e-10, abs=1e-300)
    sol = riemann(np.linspace(-2.0, 2.0, 101) * a, 1.0, left, right, gamma)
    for key in ("rho", "v", "pressure", "u"):
        assert np.all(np.isfinite(sol[key])), key


def test_cold_side_strong_shock():
    """A shock into a cold (P = 0) gas has the strong-shock density jump."""
    gamma = GAMMA_53
    s = star_state((1.0, 0.0, 1.0), (1.0, 0.0, 0.0), gamma)
    assert s["wave_right"] == "shock"
    assert s["rho_star_right"] == pytest.approx((gamma + 1.0) / (gamma - 1.0), rel=RTOL_STAR)
    sol = riemann(
        np.array([2.0 * s["shock_speed_right"]]), 1.0, (1.0, 0.0, 1.0), (1.0, 0.0, 0.0), gamma
    )
    assert sol["pressure"][0] == 0.0 and sol["u"][0] == 0.0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        pytest.param({"left": (0.0, 0.0, 1.0)}, "left", id="left_rho=0"),
        pytest.param({"left": (-1.0, 0.0, 1.0)}, "left", id="left_rho<0"),
        pytest.param({"right": (0.125, 0.0, -0.1)}, "right", id="right_P<0"),
        pytest.param({"right": (0.125, 0.0)}, "right", id="right_len=2"),
        pytest.param({"left": (1.0, math.nan, 1.0)}, "left", id="left_nan"),
        pytest.param({"left": "abc"}, "left", id="left_str"),
        pytest.param({"gamma": 1.0}, "gamma", id="gamma=1"),
        pytest.param({"gamma": 0.5}, "gamma", id="gamma=0.5"),
        pytest.param({"gamma": math.inf}, "gamma", id="gamma=inf"),
        pytest.param({"t": -0.1}, "t", id="t<0"),
        pytest.param({"t": math.nan}, "t", id="t=nan"),
    ],
)
def test_riemann_bad_inputs(kwargs, name):
    """Invalid input raises ValueError naming the argument."""
    args = {"left": (1.0, 0.0, 1.0), "right": (0.125, 0.0, 0.1), "gamma": 1.4, "t": 0.2}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        riemann([0.0], args["t"], args["left"], args["right"], args["gamma"])
    if name != "t":
        with pytest.raises(ValueError, match=name):
            star_state(args["left"], args["right"], args["gamma"])


@pytest.mark.parametrize(
    "right",
    [pytest.param((0.125, 0.0, 0.1), id="sod_1d"), pytest.param((0.140625, 0.0, 0.1), id="sod_2d")],
)
def test_sod_periodic(right):
    """The periodic tube equals the main problem near x = 1, its mirror near 0."""
    left, gamma, t = (1.0, 0.0, 1.0), GAMMA_53, 0.2
    x = np.linspace(0.0, 2.0, 4001)
    sol = sod_periodic(x, t, left, right, gamma)
    near = np.abs(x - 1.0) <= 0.5
    main = riemann(x[near], t, left, right, gamma, x0=1.0)
    for key in ("rho", "v", "pressure", "u"):
        np.testing.assert_array_equal(sol[key][near], main[key], err_msg=key)
    # Zero velocities: the set-up is symmetric under x -> 3 - x (mod 2).
    xs = x[(x > 0.0) & (x < 2.0)]
    a = sod_periodic(xs, t, left, right, gamma)
    b = sod_periodic(np.mod(3.0 - xs, 2.0), t, left, right, gamma)
    for key, sign in (("rho", 1.0), ("v", -1.0), ("pressure", 1.0)):
        np.testing.assert_allclose(a[key], sign * b[key], rtol=RTOL_MIRROR, atol=1e-15, err_msg=key)
    # Near x = 0 = 2 the mirror problem has the right state on its left.
    mirror = riemann(np.array([-0.3, -0.1, 0.1, 0.3]), t, right, left, gamma)
    wrapped = sod_periodic(np.array([1.7, 1.9, 0.1, 0.3]), t, left, right, gamma)
    for key in ("rho", "v", "pressure"):
        np.testing.assert_allclose(wrapped[key], mirror[key], rtol=RTOL_MIRROR, err_msg=key)
    # Periodic in x.
    shifted = sod_periodic(x + 2.0, t, left, right, gamma)
    np.testing.assert_allclose(shifted["rho"], sol["rho"], rtol=RTOL_MIRROR)
    # t = 0 gives the initial lattice states.
    init = sod_periodic(np.array([0.2, 0.9, 1.1, 1.9]), 0.0, left, right, gamma)
    np.testing.assert_array_equal(init["rho"], [1.0, 1.0, right[0], right[0]])
    with pytest.raises(ValueError, match="too late"):
        sod_periodic(x, 1.0, left, right, gamma)
    with pytest.raises(ValueError, match="box"):
        sod_periodic(x, t, left, right, gamma, box=0.0)
