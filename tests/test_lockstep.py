"""Lockstep: the C engine and the JAX oracle, started from the same state, agree.

`initialise` from the same initial conditions, then one KDK step from the same
initialised state, in 1D/2D/3D on random non-uniform particles (h spread 2×) with
both kernels and both C interaction modes: every field (and dt) agrees to 1e-10
relative with the rule of equations.md §6, ``|a − b| <= rtol · max(|a|, |b|, rms)``.
"""

import numpy as np
import pytest
from conftest import random_state

from jaxsph import driver, engine_c
from jaxsph.oracle.state import PARTICLE_FIELDS

RTOL_LOCKSTEP = 1e-10  # equations.md §6
SIZES = {1: 64, 2: 200, 3: 400}

pytestmark = pytest.mark.skipif(not engine_c.available(),
                                reason="librefsph.so not built (see tests/test_engine_c.py)")


def worst_difference(a, b):
    """Largest relative difference of two arrays under the §6 rule, and where."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    rms = float(np.sqrt(np.mean(a * a))) if a.size else 0.0
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), rms)
    d = np.where(scale > 0, np.abs(a - b) / np.where(scale > 0, scale, 1.0), 0.0)
    k = int(np.argmax(d))
    return float(d.max()), (k // (d.size // d.shape[0]) if d.ndim else 0)


#: The noise floor: today every field agrees to round-off, far below this, so a bug of
#: 1e-10 (the lockstep tolerance) stands at least 100x above the noise. Measured
#: 2026-12-18 (each test prints its worst per field with `-s`): at most 6.3e-15
#: (balsara, 2D initialise), 5.7e-15 after one step (3D); x, m, id agree exactly.
ROUNDOFF = 1e-12
#: Fields allowed above `ROUNDOFF`, with the reason (none today).
ROUNDOFF_EXCEPTIONS: dict[str, float] = {}


def assert_agree(c_fields, oracle, what):
    """Assert every field agrees to 1e-10 and to the noise floor; return the worst of each."""
    ids = np.asarray(oracle.id)
    worst_by_field, where = {}, {}
    for name in (*PARTICLE_FIELDS, "dt"):
        ref = oracle.dt if name == "dt" else getattr(oracle, name)
        worst_by_field[name], i = worst_difference(c_fields[name], ref)
        where[name] = ids[i] if name != "dt" else -1
    print(f"{what}: " + ", ".join(f"{k} {v:.1e}" for k, v in worst_by_field.items()))
    for name, worst in worst_by_field.items():
        assert worst <= RTOL_LOCKSTEP, f"{what}: {name} differs by {worst:.3g} at {where[name]}"
        floor = ROUNDOFF_EXCEPTIONS.get(name, ROUNDOFF)
        assert worst <= floor, (f"{what}: {name} differs by {worst:.3g} at particle "
                                f"{where[name]}, above the round-off floor {floor:.0e}")
    return worst_by_field


#: Every dimension with the cubic spline; Wendland C2 in 3D (where its support and
#: normalisation differ most from 1D/2D), and in 1D/2D with `-m slow`.
LOCKSTEP_CASES = [pytest.param(d, k, id=f"kernel={k}-dim={d}",
                               marks=pytest.mark.slow if (k, d) in {("wendland_c2", 1),
                                                                    ("wendland_c2", 2)} else ())
                  for k in ("cubic_spline", "wendland_c2") for d in (1, 2, 3)]


@pytest.mark.parametrize("dim, kernel", LOCKSTEP_CASES)
def test_lockstep_one_step(dim, kernel):
    state, params = random_state(dim, SIZES[dim], kernel=kernel, seed=dim, h_spread=2.0)
    params = params.replace(integrator="global")  # one KDK step of a given dt
    s0 = driver.initialise(state, params)
    dt = 0.5 * float(s0.dt)
    s1 = driver.step(s0, params, dt)
    for mode in ("symmetric", "deterministic"):
        with engine_c.Engine(state, params, threads=2, mode=mode) as eng:
            eng.initialise()
            assert_agree(eng.fields(), s0, f"dim={dim} {kernel} initialise, {mode}")
        with engine_c.Engine.from_state(s0, params, threads=2, mode=mode) as eng:
            eng.step(dt)
            assert_agree(eng.fields(), s1, f"dim={dim} {kernel} one step, {mode}")
