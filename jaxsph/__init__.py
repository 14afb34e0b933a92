"""jaxsph: a reference and cross-check suite for smoothed particle hydrodynamics.

The JAX oracle (``kernels``, ``cells``, ``density``, ``force``, ``integrate``) runs
SWIFT's Minimal SPH in double precision; ``engine_c`` drives the C task engine;
``validate`` and ``crosscheck`` compare them with each other and with the exact
Sod and Sedov solutions of ``analytic``.

Importing the package enables JAX's 64-bit mode: the oracle is float64 only.
"""

import importlib

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

_LAZY = {
    "step": ("jaxsph.oracle.integrate", "step"),
    "evolve": ("jaxsph.oracle.integrate", "evolve"),
    "initialise": ("jaxsph.oracle.integrate", "initialise"),
    "make_case": ("jaxsph.cases", "make_case"),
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
