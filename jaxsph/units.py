"""Unit systems of a run and conversions with `astropy.units` (``formats.md`` "Units").

A run works in code units; a `UnitSystem` records what one code unit of mass,
length, time, current and temperature is in cgs, exactly the five attributes of
the HDF5 ``/Units`` group. The default is cgs with every unit 1. A quantity of
code-unit dimension ``M^a L^b t^c I^d T^e`` (the five *unit exponents* every
snapshot dataset carries) is worth ``U_M^a U_L^b U_t^c U_I^d U_T^e`` in cgs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import numpy as np

#: The five HDF5 attribute names of a ``/Units`` group, in the order of
#: `UnitSystem`'s fields and of every exponent tuple (U_M, U_L, U_t, U_I, U_T).
HDF5_UNIT_NAMES = (
    "Unit mass in cgs (U_M)",
    "Unit length in cgs (U_L)",
    "Unit time in cgs (U_t)",
    "Unit current in cgs (U_I)",
    "Unit temperature in cgs (U_T)",
)

_FIELDS = ("mass", "length", "time", "current", "temperature")


@dataclasses.dataclass(frozen=True)
class UnitSystem:
    """What one code unit is worth in cgs (g, cm, s, A, K).

    Parameters
    ----------
    mass, length, time, current, temperature : float
        The code units in g, cm, s, A and K (all finite and > 0).
    name : str
        A label for reports (``"cgs"``, ``"ism"``); not written to files and not
        compared (two systems with the same five units are equal).
    """

    mass: float = 1.0
    length: float = 1.0
    time: float = 1.0
    current: float = 1.0
    temperature: float = 1.0
    name: str = dataclasses.field(default="cgs", compare=False)

    def __post_init__(self) -> None:
        for field, hdf5 in zip(_FIELDS, HDF5_UNIT_NAMES, strict=True):
            val = float(getattr(self, field))
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"{hdf5} is {val!r}, must be finite and > 0")
            object.__setattr__(self, field, val)

    @property
    def values(self) -> tuple[float, float, float, float, float]:
        """The five units in cgs, ordered (U_M, U_L, U_t, U_I, U_T)."""
        return tuple(getattr(self, f) for f in _FIELDS)

    def factor(self, exponents: Sequence[float]) -> float:
        """Return the cgs value of one code unit of a quantity.

        Parameters
        ----------
        exponents : sequence of 5 floats
            The unit exponents (U_M, U_L, U_t, U_I, U_T) of the quantity.

        Returns
        -------
        float
            ``prod(U_k ** exponents[k])``, the "Conversion factor to CGS" of a
            snapshot dataset.
        """
        if len(exponents) != 5:
            raise ValueError(f"exponents are {list(exponents)}, need 5 (U_M, U_L, U_t, U_I, U_T)")
        out = 1.0
        for unit, power in zip(self.values, exponents, strict=True):
            if power != 0:
                out *= unit ** float(power)
        return out

    def hdf5_attrs(self) -> dict[str, np.ndarray]:
        """Return the ``/Units`` attributes, each a 1-element float64 array."""
        return {k: np.array([v], dtype=np.float64) for k, v in
                zip(HDF5_UNIT_NAMES, self.values, strict=True)}

    @classmethod
    def from_hdf5_attrs(cls, attrs: Mapping, where: str = "/Units") -> "UnitSystem":
        """Build a unit system from ``/Units``-style attributes.

        Parameters
        ----------
        attrs : mapping
            Attribute name to value (a scalar or a 1-element array, as SWIFT's own
            ``makeIC.py`` and its snapshots write them respectively).
        where : str
            Group name used in error messages.

        Returns
        -------
        UnitSystem
            The units; raises ``ValueError`` naming the attribute if one is
            missing, not a single number, or not positive.
        """
        vals = []
        for name in HDF5_UNIT_NAMES:
            try:  # h5py raises RuntimeError (or worse) on damaged metadata
                present = name in attrs
                value = attrs[name] if present else None
            except (OSError, RuntimeError, KeyError, TypeError, ValueError,
                    AttributeError) as err:
                text = " ".join(str(err).split()) or type(err).__name__
                raise ValueError(f"{where}: cannot read attribute {name!r}: {text}") from None
            if not present:
                raise ValueError(f"{where}: attribute {name!r} is missing")
            arr = np.asarray(value)
            if arr.size != 1 or arr.dtype.kind not in "iuf":
                raise ValueError(f"{where}: attribute {name!r} is {arr.tolist()!r}, "
                                 "must be one number")
            vals.append(float(arr.reshape(-1)[0]))
        try:
            return cls(*vals, name="file")
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None

    def as_dict(self) -> dict[str, float]:
        """Return ``{"mass": U_M, "length": U_L, ...}`` in cgs."""
        return {f: getattr(self, f) for f in _FIELDS}


#: cgs, every unit 1: the default code units of every built-in case.
CGS = UnitSystem()


def ism() -> UnitSystem:
    """Return the unit system for blast waves in the interstellar medium.

    1 pc, 1 M_sun, 1 kyr (astropy's IAU values), 1 A, 1 K. In these units a
    1e51 erg supernova is E ~ 53, the ambient density of n_H = 1 cm^-3 is
    rho ~ 0.025, 1e4 yr is t = 10 and shock speeds of a few hundred km/s are
    ~ 0.5 (1 pc/kyr = 978 km/s), so every number a run meets is O(1e-2 .. 1e2).
    """
    import astropy.units as u

    return UnitSystem(
        mass=float((1 * u.M_sun).to_value(u.g)),
        length=float((1 * u.pc).to_value(u.cm)),
        time=float((1 * u.kyr).to_value(u.s)),
        current=1.0,
        temperature=1.0,
        name="ism",
    )


def unit_system(spec) -> UnitSystem:
    """Return the unit system named by ``spec``.

    Parameters
    ----------
    spec : None, str or UnitSystem
        ``None``, ``"cgs"`` or ``"code"`` for cgs; ``"ism"`` for `ism`; a
        `UnitSystem` is returned unchanged.

    Returns
    -------
    UnitSystem
        The units; ``ValueError`` for an unknown name.
    """
    if spec is None:
        return CGS
    if isinstance(spec, UnitSystem):
        return spec
    if isinstance(spec, str):
        key = spec.strip().lower()
        if key in ("cgs", "code"):
            return CGS
        if key == "ism":
            return ism()
    raise ValueError(f"units is {spec!r}, must be 'cgs' or 'ism' (or a UnitSystem)")


def exponents_of(unit) -> tuple[float, float, float, float, float]:
    """Return the unit exponents (U_M, U_L, U_t, U_I, U_T) of an astropy unit.

    Parameters
    ----------
    unit : astropy.units.UnitBase or Quantity
        E.g. ``u.erg`` gives (1, 2, -2, 0, 0).

    Returns
    -------
    tuple of 5 floats
        The powers of g, cm, s, A and K in ``unit``'s cgs decomposition;
        ``ValueError`` if it has other dimensions (e.g. a candela).
    """
    import astropy.units as u

    unit = getattr(unit, "unit", unit)
    bases = [u.g, u.cm, u.s, u.A, u.K]
    dec = unit.decompose(bases=bases)
    powers = dict(zip(dec.bases, dec.powers, strict=True))
    return tuple(float(powers.get(b, 0)) for b in bases)


def to_code(quantity, system: UnitSystem):
    """Convert an astropy quantity to code units of ``system``.

    Parameters
    ----------
    quantity : astropy.units.Quantity, float or array_like
        A physical quantity (any units astropy can decompose into g, cm, s, A,
        K); a plain number is taken to be in code units already and returned
        unchanged.
    system : UnitSystem
        The code units.

    Returns
    -------
    float or numpy.ndarray
        The value in code units.
    """
    import astropy.units as u

    if not isinstance(quantity, u.Quantity):
        return quantity
    exps = exponents_of(quantity.unit)
    cgs = quantity.unit.decompose(bases=[u.g, u.cm, u.s, u.A, u.K])
    value = np.asarray(quantity.value) * cgs.scale / system.factor(exps)
    return float(value) if value.ndim == 0 else value


def to_quantity(value, exponents: Sequence[float], system: UnitSystem):
    """Attach cgs units to a code-unit value.

    Parameters
    ----------
    value : float or array_like
        A value in the code units of ``system``.
    exponents : sequence of 5 floats
        Its unit exponents (U_M, U_L, U_t, U_I, U_T).
    system : UnitSystem
        The code units.

    Returns
    -------
    astropy.units.Quantity
        The value in g^a cm^b s^c A^d K^e.
    """
    import astropy.units as u

    unit = u.dimensionless_unscaled
    for base, power in zip((u.g, u.cm, u.s, u.A, u.K), exponents, strict=True):
        if power != 0:
            unit = unit * base ** float(power)
    return np.asarray(value, dtype=np.float64) * system.factor(exponents) * unit
