"""One set of run-parameter defaults: the C engine's against `jaxsph.oracle.state.Params`.

Every field of ``struct refsph_params`` that `Params` also has (all of Params' fields)
must default to the same value, bit for bit, in ``refsph_params_default()`` (the C
table, read through the ctypes mirror) and in the dataclass (`PARAM_DEFAULTS`); the
kernel support ratio gamma_K must be the same number in both engines.
"""

import ctypes
import math

import numpy as np
import pytest

from jaxsph import cases, engine_c, refsph_lib
from jaxsph.oracle import kernels
from jaxsph.oracle.state import KERNELS, PARAM_DEFAULTS, Params


@pytest.fixture(scope="module")
def c_defaults():
    """The C defaults by field name (skipped where no library is built)."""
    try:
        lib = refsph_lib.load()
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    p = refsph_lib.Params()
    lib.refsph_params_default(ctypes.byref(p))
    _, fields = engine_c.struct_layout("refsph_params")
    out = {}
    for name, _, _ in fields:
        val = getattr(p, name)
        out[name] = tuple(val) if isinstance(val, ctypes.Array) else val
    return out


def _bits(val) -> tuple:
    """Exact identity of a number or tuple of numbers (inf, -0.0 and nan included)."""
    return tuple(np.asarray(val, dtype=np.float64).reshape(-1).view(np.uint64).tolist())


def test_every_python_parameter_is_a_c_parameter(c_defaults):
    missing = sorted(set(PARAM_DEFAULTS) - set(c_defaults))
    assert not missing, f"Params fields without a struct refsph_params field: {missing}"


@pytest.mark.parametrize("name", sorted(PARAM_DEFAULTS))
def test_c_default_equals_python_default(c_defaults, name):
    py, c = PARAM_DEFAULTS[name], c_defaults[name]
    names = {"kernel": engine_c.KERNELS, "integrator": engine_c.INTEGRATORS}
    if name in names:
        c = {v: k for k, v in names[name].items()}[c]
        assert c == py, f"default {name}: C {c!r}, Python {py!r}"
        return
    assert _bits(c) == _bits(py), f"default {name}: C {c!r}, Python {py!r}"


def test_defaults_table_is_the_dataclass():
    assert PARAM_DEFAULTS == {k: getattr(Params(), k) for k in PARAM_DEFAULTS}
    assert (cases.GAMMA, cases.ETA, cases.CFL, cases.ALPHA) == (
        Params().gamma, Params().eta, Params().cfl, Params().alpha)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_gamma_is_the_same_in_c_and_python(c_defaults, kernel, dim):
    c = refsph_lib.load().refsph_kernel_gamma(engine_c.KERNELS[kernel], dim)
    py = kernels.kernel_gamma(dim, kernel)
    assert _bits(c) == _bits(py), f"gamma_K of {kernel} in {dim}D: C {c!r}, Python {py!r}"
    assert math.isfinite(c) and c > 1.0
