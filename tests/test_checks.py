"""Input checks: every bad-input class raises ValueError naming field, particle id, value."""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jaxsph import checks  # noqa: E402
from jaxsph.oracle.kernels import kernel_gamma  # noqa: E402

N = 20
BAD = 7  # index of the particle made bad
BAD_ID = 107  # its id: ids are 100 + index, so a message naming the index is wrong


def good(dim=3):
    """A valid particle set in the box (1, 0.5, 2)."""
    rng = np.random.default_rng(1)
    box = np.array([1.0, 0.5, 2.0])
    x = rng.random((N, 3)) * box
    v = rng.normal(size=(N, 3))
    x[:, dim:] = 0.0
    v[:, dim:] = 0.0
    return dict(x=x, v=v, m=np.full(N, 0.01), h=np.full(N, 0.05), u=np.full(N, 1.5),
                ids=np.arange(N, dtype=np.int64) + 100, box=box, dim=dim)


def set_(field, value, index=BAD, comp=None):
    def mutate(a):
        arr = a[field].copy()
        if comp is None:
            arr[index] = value
        else:
            arr[index, comp] = value
        a[field] = arr
    return mutate


def replace(field, value):
    def mutate(a):
        a[field] = value(a[field]) if callable(value) else value
    return mutate


# (id, dim, mutation, substrings the message must contain)
CASES = [
    ("x_nan", 3, set_("x", np.nan, comp=1), ["x[1] of particle 107 is nan, must be finite"]),
    ("v_inf", 3, set_("v", np.inf, comp=2), ["v[2] of particle 107 is inf, must be finite"]),
    ("m_nan", 3, set_("m", np.nan), ["m of particle 107 is nan, must be finite"]),
    ("h_inf", 3, set_("h", -np.inf), ["h of particle 107 is -inf, must be finite"]),
    ("u_nan", 3, set_("u", np.nan), ["u of particle 107 is nan, must be finite"]),
    ("m_zero", 3, set_("m", 0.0), ["m of particle 107 is 0, must be > 0"]),
    ("m_negative", 3, set_("m", -1e-3), ["m of particle 107 is -0.001, must be > 0"]),
    ("h_negative", 3, set_("h", -0.1), ["h of particle 107 is -0.1, must be > 0"]),
    ("h_zero", 3, set_("h", 0.0), ["h of particle 107 is 0, must be > 0"]),
    ("u_negative", 3, set_("u", -2.5), ["u of particle 107 is -2.5, must be >= 0"]),
    ("x_at_L", 3, set_("x", 1.0, comp=0), ["x[0] of particle 107 is 1, must be in [0, 1)"]),
    ("x_negative", 3, set_("x", -0.25, comp=0),
     ["x[0] of particle 107 is -0.25, must be in [0, 1)"]),
    ("y_outside", 2, set_("x", 0.75, comp=1),
     ["x[1] of particle 107 is 0.75, must be in [0, 0.5)"]),
    ("y_beyond_dim1", 1, set_("x", 0.2, comp=1),
     ["Dimension is 1 but particle 107 has x[1] = 0.2, must be 0"]),
    ("vz_beyond_dim2", 2, set_("v", 0.3, comp=2),
     ["Dimension is 2 but particle 107 has v[2] = 0.3, must be 0"]),
    ("duplicate_id", 3, set_("ids", 103), ["id 103 is used by 2 particles", "ids must be unique"]),
    ("negative_id", 3, set_("ids", -5), ["id of particle -5 is -5, must be >= 0"]),
    ("search_radius", 3, set_("h", 0.2),
     ["h of particle 107 is 0.2, must be < 0.136931", "L/2 = 0.25 on axis y"]),
    ("search_radius_1d", 1, set_("h", 0.3), ["h of particle 107 is 0.3, must be < 0.288675"]),
    ("n_zero", 3, lambda a: a.update(x=np.zeros((0, 3)), v=np.zeros((0, 3)), m=np.zeros(0),
                                      h=np.zeros(0), u=np.zeros(0), ids=np.zeros(0, np.int64)),
     ["no particles (N = 0)"]),
    ("x_shape", 3, replace("x", lambda x: x[:, :2]), ["x has shape (20, 2), must be (N, 3)"]),
    ("m_length", 3, replace("m", np.full(N + 1, 0.01)),
     ["m has shape (21,), must be (N,) = (20,)"]),
    ("x_float32", 3, replace("x", lambda x: x.astype(np.float32)),
     ["x has dtype float32, must be float64", "jax_enable_x64"]),
    ("u_float32", 3, replace("u", lambda u: u.astype(np.float32)),
     ["u has dtype float32, must be float64"]),
    ("ids_float", 3, replace("ids", lambda i: i.astype(np.float64)),
     ["id has dtype float64, must be an integer type"]),
    ("box_negative", 3, replace("box", np.array([1.0, -1.0, 1.0])),
     ["box is [1.0, -1.0, 1.0], must be 3 finite positive sides"]),
    ("box_shape", 3, replace("box", np.array([1.0, 1.0])), ["box is [1.0, 1.0]"]),
    ("dim_4", 3, replace("dim", 4), ["dim is 4, must be 1, 2 or 3"]),
]


@pytest.mark.parametrize("case_id,dim,mutate,expect", CASES, ids=[c[0] for c in CASES])
def test_bad_input_raises_naming_field_and_particle(case_id, dim, mutate, expect):
    args = good(dim)
    mutate(args)
    with pytest.raises(ValueError) as excinfo:
        checks.check_particles(**args)
    msg = str(excinfo.value)
    assert "\n" not in msg
    for text in expect:
        assert text in msg, f"{text!r} not in {msg!r}"


GLOBAL = {"n_zero", "x_shape", "m_length", "x_float32", "u_float32", "ids_float", "box_negative",
          "box_shape", "dim_4"}  # classes about the whole input, not one particle
PER_PARTICLE = [c for c in CASES if c[0] not in GLOBAL]


@pytest.mark.parametrize("case_id,dim,mutate,expect", PER_PARTICLE,
                         ids=[c[0] for c in PER_PARTICLE])
def test_error_records_field_and_id(case_id, dim, mutate, expect):
    args = good(dim)
    mutate(args)
    with pytest.raises(checks.InputError) as excinfo:
        checks.check_particles(**args)
    err = excinfo.value
    assert err.field in ("x", "v", "m", "h", "u", "id")
    assert err.particle_id is not None


@pytest.mark.parametrize("dim", [1, 2, 3], ids=lambda d: f"dim={d}")
def test_good_input_passes(dim):
    checks.check_particles(**good(dim))


def test_first_bad_particle_is_named():
    args = good()
    args["h"][[3, 11]] = -1.0
    with pytest.raises(ValueError, match="particle 103 "):
        checks.check_particles(**args)


def test_unknown_kernel():
    with pytest.raises(ValueError, match="kernel is 'gauss', must be one of cubic_spline"):
        checks.check_particles(**good(), kernel="gauss")


@pytest.mark.parametrize("kernel", checks.KERNELS)
def test_search_radius_uses_kernel_gamma(kernel):
    # H = gamma_K h just below and at L/2 on the smallest active side (0.5).
    args = good()
    gamma_k = kernel_gamma(3, kernel)
    args["h"] = np.full(N, 0.25 / gamma_k * (1 - 1e-12))
    checks.check_particles(**args, kernel=kernel)
    args["h"][BAD] = 0.25 / gamma_k * (1 + 1e-12)
    with pytest.raises(ValueError, match="particle 107"):
        checks.check_particles(**args, kernel=kernel)


def test_kernel_gamma_values():
    # The checks use the oracle's gamma_K (equations.md §1): SWIFT's float literals to
    # their 7 digits.
    assert kernel_gamma(3, "cubic_spline") == pytest.approx(1.825742, abs=5e-7)
    assert kernel_gamma(2, "cubic_spline") == pytest.approx(1.778002, abs=5e-7)
    assert kernel_gamma(1, "cubic_spline") == pytest.approx(1.732051, abs=5e-7)
    assert kernel_gamma(1, "wendland_c2") == pytest.approx(1.620185, abs=5e-7)
    assert kernel_gamma(2, "wendland_c2") == pytest.approx(1.897367, abs=5e-7)
    assert kernel_gamma(3, "wendland_c2") == pytest.approx(1.936492, abs=5e-7)


def test_jax_arrays_accepted():
    import jax.numpy as jnp

    args = good()
    for k in ("x", "v", "m", "h", "u", "ids"):
        args[k] = jnp.asarray(args[k])
    checks.check_particles(**args)


def test_fmt():
    assert checks.fmt(-0.1) == "-0.1"
    assert checks.fmt(2.0) == "2"
    assert checks.fmt(float("nan")) == "nan"
    assert checks.fmt(1e20) == "1e+20"
