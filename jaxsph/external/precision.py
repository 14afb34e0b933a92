"""The precision model: how far a correct code may be from the oracle.

``--precision`` and ``--h-tolerance`` of ``crosscheck --engine-cmd``.

A code that works in single precision and stops its h iteration at a relative step
``h_tolerance`` cannot agree with the oracle (double precision, h to 1e-12) to the
lockstep's 1e-10. For each check and field the model allows

    tol(field) = margin * (max(a_field, eps_floor) * eps + b_field * h_tol)

with ``eps`` the unit round-off of the code's precision (2^-24 for float32, 2^-53 for
float64) and ``h_tol`` the larger of the code's h tolerance and the oracle's. The
coefficients ``a`` and ``b`` are measured (``validation/calibrate_external.py``):
``a`` from correct runs written at reduced precision, ``b`` from correct runs with a
loose h tolerance, each the worst over the built-in cases. ``eps_floor`` is an
allowance, not a measurement, for what written-out float32 does not show: a code that
computes in float32 rounds at every operation, so a loop's sum over its neighbours
carries about sqrt(N_ngb) roundings (8 for up to 64 neighbours) and a run about
sqrt(N_steps) times that. The margin covers the other lattices and resolutions.
The numbers live in one table, ``validation/precision_model.toml``; how they were
measured is in docs/validating-your-code.md "The precision model".
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from jaxsph.checks import InputError
from jaxsph.oracle.state import PARAM_DEFAULTS

#: Unit round-off of each precision a code may compute and write in.
EPS = {"float32": 2.0 ** -24, "float64": 2.0 ** -53}
#: The checks the model has tolerances for: one step against the oracle's identical step;
#: the density and force loops re-evaluated at the code's own state; the relative L1
#: distance of a free run's end state from the oracle's.
CHECKS = ("one_step", "loops", "free")
#: The oracle's own h tolerance: the floor of ``h_tol``.
ORACLE_H_TOLERANCE = float(PARAM_DEFAULTS["h_tolerance"])
MODEL_FILE = "precision_model.toml"


def model_path() -> Path:
    """Locate ``precision_model.toml``: installed beside the package, else in the repository."""
    here = Path(__file__).resolve().parent.parent
    for candidate in (here / MODEL_FILE, here.parent / "validation" / MODEL_FILE):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"{MODEL_FILE} not found beside the jaxsph package or in "
                            "validation/; reinstall with `pip install .`")


def load_table() -> dict:
    """Return the model's table: per check, ``margin`` and the ``eps`` / ``h_tolerance`` tables."""
    with open(model_path(), "rb") as f:
        return tomllib.load(f)


@dataclasses.dataclass(frozen=True)
class PrecisionModel:
    """Tolerances for a code of one precision and h tolerance.

    Attributes
    ----------
    precision : {"float32", "float64"}
        What the code computes (and writes) in.
    h_tolerance : float
        The code's relative h tolerance (SWIFT's ``SPH:h_tolerance``, 1e-4 by default).
    """

    precision: str = "float32"
    h_tolerance: float = 1e-4

    def __post_init__(self):
        if self.precision not in EPS:
            raise InputError(f"precision is {self.precision!r}, must be float32 or float64",
                             field="precision")
        h = self.h_tolerance
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not 0 <= h < 1:
            raise InputError(f"h tolerance is {h!r}, must be a number in [0, 1)",
                             field="h_tolerance")

    @property
    def eps(self) -> float:
        """Unit round-off of the precision."""
        return EPS[self.precision]

    @property
    def h_tol(self) -> float:
        """The h tolerance the model uses: the code's, at least the oracle's."""
        return max(float(self.h_tolerance), ORACLE_H_TOLERANCE)

    def tolerance(self, check: str, field: str, table: dict | None = None) -> float:
        """``margin * (a * eps + b * h_tol)`` of one field of one check."""
        table = load_table() if table is None else table
        if check not in table:
            raise KeyError(f"no check {check!r} in {model_path()}")
        entry = table[check]
        if field not in entry["eps"] and field not in entry["h_tolerance"]:
            raise KeyError(f"no tolerance for field {field!r} of check {check!r} in "
                           f"{model_path()}")
        a = max(float(entry["eps"].get(field, 0.0)), float(entry["eps_floor"]))
        b = float(entry["h_tolerance"].get(field, 0.0))
        return float(entry["margin"]) * (a * self.eps + b * self.h_tol)

    def tolerances(self, check: str) -> dict[str, float]:
        """Every field's tolerance of one check."""
        table = load_table()
        fields = set(table[check]["eps"]) | set(table[check]["h_tolerance"])
        return {f: self.tolerance(check, f, table) for f in sorted(fields)}

    def describe(self) -> str:
        """One line for reports."""
        return (f"precision model: {self.precision} (eps {self.eps:.3g}), h tolerance "
                f"{self.h_tol:.3g}")
