"""The SWIFT layout of HDF5 files (``formats.md``): groups, datasets, attributes, file names.

`HDF5_FIELDS` is the one table of ``/PartType0`` dataset names, unit exponents
and descriptions, read by the writers and the readers alike; the C engine's
writer keeps an equal table (``refsph --list-fields``), compared by
``tests/test_io.py``.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from jaxsph.oracle.state import PARAM_DEFAULTS

#: Number of SWIFT particle types (Gas, DM, DMBackground, Sink, Stars, BH, Neutrino).
N_PART_TYPES = 7
#: The group of the gas particles, the only type jaxsph reads and writes.
GAS_GROUP = "PartType0"
#: Dataset attributes holding the unit exponents (U_M, U_L, U_t, U_I, U_T).
EXPONENT_ATTRS = ("U_M exponent", "U_L exponent", "U_t exponent", "U_I exponent",
                  "U_T exponent")
#: Dataset attribute holding the factor from code units to cgs.
CONVERSION_ATTR = "Conversion factor to CGS (not including cosmological corrections)"
#: The same factor with cosmological corrections (equal: jaxsph runs have a = 1).
PHYSICAL_CONVERSION_ATTR = "Conversion factor to physical CGS (including cosmological corrections)"


class HDF5Field(NamedTuple):
    """One row of the HDF5 table.

    Attributes
    ----------
    field : str
        The particle field (``state.PARTICLE_FIELDS``), or one of the `WRITTEN_ONLY`
        rows: ``entropy`` (from ``u`` and ``rho``) and ``v_snapshot`` (the velocity
        at the snapshot time, ``Velocities``: `v` with one global step, the time-bin
        output velocity of ``docs/timebins.md`` §7 with bins).
    dataset : str
        The ``/PartType0`` dataset name in snapshots.
    ic_dataset : str or None
        The name in initial conditions (SWIFT's singular spelling), ``None`` for
        fields an IC file does not hold.
    exponents : tuple of 5 floats
        Unit exponents (U_M, U_L, U_t, U_I, U_T), as SWIFT writes them in every
        dimension (a 1D density is still labelled mass/length^3).
    gamma_exponents : tuple of 5 floats
        Multiples of the adiabatic index added to `exponents` (only entropies,
        A = P / rho^gamma, have them).
    description : str
        The dataset's ``Description`` attribute.
    dtype : str
        The dataset's type in the file: ``f8``, ``u8`` (ids) or ``i1`` (time bins).
    """

    field: str
    dataset: str
    ic_dataset: str | None
    exponents: tuple[float, float, float, float, float]
    gamma_exponents: tuple[float, float, float, float, float]
    description: str
    dtype: str = "f8"

    def unit_exponents(self, gamma: float = PARAM_DEFAULTS["gamma"]) -> tuple[float, ...]:
        """Return the unit exponents for adiabatic index ``gamma``."""
        return tuple(float(e + gamma * g) for e, g in zip(self.exponents, self.gamma_exponents,
                                                               strict=True))


_NO_UNITS = (0, 0, 0, 0, 0)


def _row(field, dataset, ic, exps, desc, gexps=_NO_UNITS, dtype="f8") -> HDF5Field:
    return HDF5Field(field, dataset, ic, tuple(float(e) for e in exps),
                     tuple(float(e) for e in gexps), desc, dtype)


#: The one table of ``/PartType0`` datasets: field, snapshot name, IC name, unit
#: exponents (U_M, U_L, U_t, U_I, U_T), description, file type. Snapshots hold every
#: row, initial conditions the rows with an IC name (``v`` is ``Velocities`` there and
#: ``PredictedVelocities`` in a snapshot, whose ``Velocities`` is ``v_snapshot``).
HDF5_FIELDS: tuple[HDF5Field, ...] = (
    _row("x", "Coordinates", "Coordinates", (0, 1, 0, 0, 0),
         "Co-moving positions of the particles"),
    _row("v", "PredictedVelocities", "Velocities", (0, 1, -1, 0, 0),
         "Predicted velocities of the particles (what the density and force loops read)"),
    _row("m", "Masses", "Masses", (1, 0, 0, 0, 0), "Masses of the particles"),
    _row("h", "SmoothingLengths", "SmoothingLength", (0, 1, 0, 0, 0),
         "Smoothing lengths h = 2 sigma of the kernel (Dehnen & Aly 2012); "
         "support radius gamma_K h"),
    _row("u", "InternalEnergies", "InternalEnergy", (0, 2, -2, 0, 0),
         "Specific internal energies of the particles"),
    _row("id", "ParticleIDs", "ParticleIDs", _NO_UNITS, "Unique IDs of the particles",
         dtype="u8"),
    _row("v_snapshot", "Velocities", None, (0, 1, -1, 0, 0),
         "Peculiar velocities of the particles at the snapshot time"),
    _row("rho", "Densities", None, (1, -3, 0, 0, 0), "Densities of the particles"),
    _row("pressure", "Pressures", None, (1, -1, -2, 0, 0),
         "Pressures P = (gamma - 1) rho u of the particles"),
    _row("entropy", "Entropies", None, (1, -1, -2, 0, 0),
         "Entropic functions A = P / rho^gamma = (gamma - 1) u rho^(1 - gamma) of the particles",
         gexps=(-1, 3, 0, 0, 0)),
    _row("a_hydro", "Accelerations", None, (0, 1, -2, 0, 0),
         "Hydrodynamic accelerations of the particles"),
    _row("u_dt", "InternalEnergyRates", None, (0, 2, -3, 0, 0),
         "Time derivatives du/dt of the specific internal energies"),
    _row("h_dt", "SmoothingLengthRates", None, (0, 1, -1, 0, 0),
         "Time derivatives dh/dt of the smoothing lengths"),
    _row("v_sig", "SignalVelocities", None, (0, 1, -1, 0, 0),
         "Maximal signal velocities of the particles"),
    _row("soundspeed", "SoundSpeeds", None, (0, 1, -1, 0, 0),
         "Sound speeds c = sqrt(gamma P / rho) of the particles"),
    _row("rho_dh", "DensitySmoothingLengthDerivatives", None, (1, -4, 0, 0, 0),
         "Derivatives d rho / d h of the densities with respect to h"),
    _row("wcount", "WeightedNeighbourNumbers", None, (0, -3, 0, 0, 0),
         "Kernel number densities n = sum_j W(r_ij, h_i)"),
    _row("wcount_dh", "WeightedNeighbourNumberDerivatives", None, (0, -4, 0, 0, 0),
         "Derivatives d n / d h of the kernel number densities"),
    _row("div_v", "VelocityDivergences", None, (0, 0, -1, 0, 0),
         "SPH velocity divergences of the particles"),
    _row("rot_v", "VelocityCurls", None, (0, 0, -1, 0, 0),
         "SPH velocity curls of the particles"),
    _row("f_gradh", "GradhTerms", None, (1, 0, 0, 0, 0),
         "Grad-h terms f_i = phi_i (d rho_i / d h) / (1 + G_i), equations.md section 3"),
    _row("balsara", "BalsaraViscosities", None, _NO_UNITS,
         "Balsara-weighted viscosity parameters alpha B_i"),
    _row("v_full", "FullVelocities", None, (0, 1, -1, 0, 0),
         "Full-step velocities the kicks advance (timebins.md v-hat; equal to the predicted "
         "ones between global steps)"),
    _row("u_full", "FullInternalEnergies", None, (0, 2, -2, 0, 0),
         "Full-step specific internal energies the kicks advance (timebins.md u-hat)"),
    _row("time_bin", "TimeBins", None, _NO_UNITS,
         "Time bins of the particles: steps of 2^(bin+1) ticks (0: none yet)", dtype="i1"),
)

#: Rows written from other fields, not read back into the State.
WRITTEN_ONLY = ("entropy", "v_snapshot")

#: The rows an initial-conditions file holds (those with an IC name).
IC_ROWS = tuple(f for f in HDF5_FIELDS if f.ic_dataset is not None)
#: The rows read back from a snapshot into the State (every particle field).
STATE_ROWS = tuple(f for f in HDF5_FIELDS if f.field not in WRITTEN_ONLY)
#: The ``/Header`` attributes a restart file has beyond those of any snapshot
#: (``formats.md`` §2 "Restart files").
RESTART_ATTRS = ("Integrator", "IntegerTime", "TimeLineBegin", "TimeLineEnd", "TimeStep")


def snapshot_path(directory, index: int, base: str = "snapshot") -> str:
    """Return ``<directory>/<base>_NNNN.hdf5`` (``formats.md`` "Snapshots").

    Parameters
    ----------
    directory : str or os.PathLike
        Output directory.
    index : int
        Snapshot number, >= 0.
    base : str
        File name stem.

    Returns
    -------
    str
        The path, with the index zero-padded to 4 digits.
    """
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
        raise ValueError(f"snapshot index is {index!r}, must be an integer >= 0")
    return os.path.join(os.fspath(directory), f"{base}_{int(index):04d}.hdf5")


def list_fields() -> list[str]:
    """Return the HDF5 table as lines ``field dataset U_M U_L U_t U_I U_T`` (gamma = 5/3).

    The same format as ``refsph --list-fields``, for comparing the two engines.
    """
    return [" ".join([row.field, row.dataset] + [f"{e:.17g}" for e in row.unit_exponents()])
            for row in HDF5_FIELDS]
