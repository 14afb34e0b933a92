"""jaxsph: a reference and cross-check suite for smoothed particle hydrodynamics.

The JAX oracle runs SWIFT's Minimal SPH in double precision: its physics is
``jaxsph.oracle`` (pure, jit-able functions: kernels, cells, pairs, density,
ghost, force, integrate), its host driver ``jaxsph.driver`` (capacities,
overflow repair, runs to a time). ``engine_c`` drives the C task engine;
``validate`` and ``crosscheck`` compare them with each other and with the exact
Sod and Sedov solutions of ``analytic``; ``gradients`` differentiates whole runs.

Importing the package enables JAX's 64-bit mode (the oracle is float64 only) and
jaxsph's persistent compilation cache (``JAXSPH_JIT_CACHE=0`` turns it off;
`jaxsph.compilation.enable_persistent_cache`).
"""

import importlib

import jax

jax.config.update("jax_enable_x64", True)

from jaxsph.compilation import enable_persistent_cache  # noqa: E402

enable_persistent_cache()

__version__ = "0.1.0"

_LAZY = {
    "step": ("jaxsph.driver", "step"),
    "evolve": ("jaxsph.driver", "evolve"),
    "initialise": ("jaxsph.driver", "initialise"),
    "make_case": ("jaxsph.cases", "make_case"),
    "run": ("jaxsph.driver", "run"),
    "State": ("jaxsph.oracle.state", "State"),
    "Params": ("jaxsph.oracle.state", "Params"),
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    """Import the public API lazily, so ``import jaxsph`` stays cheap."""
    if name in _LAZY:
        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'jaxsph' has no attribute {name!r}")
