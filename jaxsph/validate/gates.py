"""Gate rows and the one table of gate thresholds (``validation/thresholds.toml``).

A gate is a named comparison of a measured number with a threshold. Every gate
of a case is evaluated and reported, passed or not (Athena++'s ``analyze``
without the bool that drops the numbers).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from jaxsph.oracle.state import PARAM_DEFAULTS

THRESHOLDS_FILE = "thresholds.toml"
#: Sub-tables of a case that record its calibration, not threshold overrides.
CALIBRATION_TABLES = ("measured", "margin", "measured_full", "margin_full",
                      "measured_bins", "margin_bins", "measured_full_bins", "margin_full_bins",
                      "measured_external", "measured_full_external")
#: Integrators whose runs have their own override tables (``[case.bins]``,
#: ``[case.full_bins]``): the base tables hold the global step's thresholds.
INTEGRATOR_TABLES = ("bins",)


@dataclasses.dataclass(frozen=True)
class Gate:
    """One gate result.

    Attributes
    ----------
    name : str
        Gate name, e.g. ``l1_rho`` or ``shock_position``.
    measured : float
        The measured value.
    threshold : float
        The bound it is compared with.
    op : str
        ``"<="`` (measured must not exceed the threshold) or ``">="``.
    unit : str
        Unit of measured and threshold ("" for dimensionless).
    description : str
        What is measured, in words.
    """

    name: str
    measured: float
    threshold: float
    op: str = "<="
    unit: str = ""
    description: str = ""

    @property
    def passed(self) -> bool:
        """Whether the gate passes (a NaN measurement fails)."""
        if not math.isfinite(self.measured):
            return False
        if self.op == "<=":
            return self.measured <= self.threshold
        if self.op == ">=":
            return self.measured >= self.threshold
        raise ValueError(f"unknown gate operator {self.op!r}")


def thresholds_path() -> Path:
    """Locate ``thresholds.toml``: installed beside the package, else in the repository."""
    here = Path(__file__).resolve().parent.parent
    for candidate in (here / THRESHOLDS_FILE, here.parent / "validation" / THRESHOLDS_FILE):
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"{THRESHOLDS_FILE} not found beside the jaxsph package or in validation/; "
        "reinstall with `pip install .`"
    )


def _load_table() -> dict:
    with open(thresholds_path(), "rb") as f:
        return tomllib.load(f)


def load_thresholds(case: str, engine: str = "jax", size: str = "ci",
                    integrator: str = PARAM_DEFAULTS["integrator"]) -> dict[str, float]:
    """Thresholds of one case, with engine-, size- and integrator-specific overrides applied.

    Parameters
    ----------
    case : str
        Case name (``sod_1d`` ...).
    engine : {"jax", "c"}
        Engine; ``[case.c]`` tables override ``[case]`` entries.
    size : {"ci", "full"}
        Size; ``[case.full]`` tables override for the full size.
    integrator : {"bins", "global"}
        ``[case.bins]`` (and ``[case.full_bins]``) override for runs with time bins
        where bins make the error different (``validation/thresholds.toml``).

    Returns
    -------
    dict
        Gate name -> threshold.
    """
    table = _load_table()
    if case not in table:
        raise KeyError(f"no thresholds for case {case!r} in {thresholds_path()}")
    entry = dict(table[case])
    nested = {k: entry.pop(k) for k in list(entry) if isinstance(entry[k], dict)}
    for k in CALIBRATION_TABLES:
        nested.pop(k, None)
    out = {k: float(v) for k, v in entry.items()}
    keys = (size, engine, f"{size}_{engine}")
    if integrator in INTEGRATOR_TABLES:
        keys += (integrator, f"{size}_{integrator}")
    for key in keys:
        if key in nested:
            out.update({k: float(v) for k, v in nested[key].items()})
    return out


def load_calibration(case: str, size: str = "ci",
                     integrator: str = PARAM_DEFAULTS["integrator"]
                     ) -> dict[str, tuple[float, float]]:
    """Measured value and margin each threshold of ``case`` was calibrated with.

    Parameters
    ----------
    case : str
        Case name.
    size : {"ci", "full"}
        ``"ci"`` reads ``[case.measured]`` / ``[case.margin]``; ``"full"`` reads
        ``[case.measured_full]`` with ``[case.margin_full]``, else ``[case.margin]``.
    integrator : {"bins", "global"}
        With ``bins``, ``[case.measured_bins]`` / ``[case.margin_bins]`` (``_full_bins``
        at full size) replace the entries of the gates they list.

    Returns
    -------
    dict
        Gate name -> (measured, margin); gates without a recorded measurement are absent.
    """
    table = _load_table()
    if case not in table:
        raise KeyError(f"no thresholds for case {case!r} in {thresholds_path()}")
    entry = table[case]
    suffix = "" if size == "ci" else f"_{size}"
    measured = dict(entry.get(f"measured{suffix}", {}))
    margin = {**entry.get("margin", {}), **entry.get(f"margin{suffix}", {})}
    if integrator in INTEGRATOR_TABLES:
        measured.update(entry.get(f"measured{suffix}_{integrator}", {}))
        margin.update(entry.get(f"margin_{integrator}", {}))
        margin.update(entry.get(f"margin{suffix}_{integrator}", {}))
    missing = sorted(set(measured) - set(margin))
    if missing:
        raise KeyError(f"{case}: no margin for {', '.join(missing)} in {thresholds_path()}")
    return {k: (float(v), float(margin[k])) for k, v in measured.items()}


def within_margin(threshold: float, measured: float, margin: float, op: str = "<=") -> bool:
    """Whether ``threshold`` is no looser than ``margin`` over ``measured``.

    A ``<=`` gate needs ``measured <= threshold <= measured * margin``, a ``>=`` gate
    ``measured / margin <= threshold <= measured``: the calibration run passes, and the
    threshold is not further from it than the documented margin.
    """
    if op == "<=":
        return measured <= threshold <= measured * margin
    if op == ">=":
        return measured / margin <= threshold <= measured
    raise ValueError(f"unknown gate operator {op!r}")
