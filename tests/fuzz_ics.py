"""Fuzz harness for the Python HDF5 readers (`jaxsph.io.read_ics`, `read_snapshot`).

A file generator with fixed seeds: from one valid initial-conditions file (the
``sod_1d`` case, 450 particles) it makes hostile files in the classes of issue 19
and reads each with both readers. Every outcome must be one of

* ``accepted``: the reader returned, and the arrays are sane (finite, the
  shapes the header claims, m and h > 0);
* ``rejected``: `ICError` whose message is one line starting with the file's
  path;

anything else (another exception, a traceback, a multi-line message, a read
slower than ``--slow`` seconds) is an ``escape`` and fails the run.

Classes (``CLASSES``): ``bitflip`` (1-8 bits flipped in the file's first 8 KiB,
the metadata), ``truncate`` (the file cut short), ``structure`` (objects
replaced by groups, datasets, named datatypes, soft links and link loops, or
deleted), ``attribute`` (``/Header`` and ``/Units`` attributes replaced by
strings, empty, compound, bool, complex, non-finite, negative, huge values and
arrays of the wrong length), ``dtype`` (datasets of other types: float16,
int8, complex, compound, strings, big-endian, IEEE binary128), ``huge_n`` (a
consistent header claiming up to 2^40 particles over chunked, never-written
datasets; ``NumPart_Total_HighWord`` wrapping), ``values`` (particle values:
nan, inf, negative, out of the box, subnormal, extreme boxes).

Run::

    python tests/fuzz_ics.py                 # short run: 20 inputs per class, seed 0
    python tests/fuzz_ics.py --long          # the long campaign: 5000 per class
    python tests/fuzz_ics.py --per-class 100 --seed 3 --keep DIR

``tests/test_hostile.py`` runs the short campaign (with fewer inputs) in CI; the
long campaign's figures are in ``benchmarks/RESULTS.md`` "Fuzzing".
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

CLASSES = ("bitflip", "truncate", "structure", "attribute", "dtype", "huge_n", "values")
OUTCOMES = ("accepted", "rejected", "escape")


def base_file(path) -> Path:
    """Write the valid seed file (``sod_1d`` ci initial conditions) to ``path``."""
    from jaxsph import cases, io

    state, params, _ = cases.build_ics("sod_1d")
    io.write_ics(path, state, box=params.box, dim=params.dim)
    return Path(path)


# ------------------------------------------------------------------ reproducers


def quad_type():
    """An IEEE binary128 HDF5 float type, which numpy cannot represent on x86."""
    tid = h5py.h5t.IEEE_F64LE.copy()
    tid.set_size(16)
    tid.set_precision(128)
    tid.set_fields(127, 112, 15, 0, 112)
    tid.set_ebias(16383)
    return tid


def replace_attr(f, group: str, name: str, value) -> None:
    """Replace attribute ``name`` of ``group`` by ``value`` (``"quad"``: a binary128)."""
    g = f[group]
    if name in g.attrs:
        del g.attrs[name]
    if isinstance(value, str) and value == "<quad>":
        h5py.h5a.create(g.id, name.encode(), quad_type(), h5py.h5s.create(h5py.h5s.SCALAR))
    elif value is not None:
        g.attrs[name] = value


def replace_dataset(f, name: str, how: str, data=None) -> None:
    """Replace ``/PartType0/<name>`` by a group, a named datatype, a link loop or ``data``."""
    gas = f["PartType0"]
    n = gas[name].shape[0] if name in gas else 0
    del gas[name]
    if how == "group":
        gas.create_group(name)
    elif how == "datatype":
        gas[name] = np.dtype("f8")
    elif how == "softloop":
        gas[name] = h5py.SoftLink(f"/PartType0/{name}")
    elif how == "dangling":
        gas[name] = h5py.SoftLink("/nowhere")
    elif how == "quad":
        h5py.h5d.create(gas.id, name.encode(), quad_type(), h5py.h5s.create_simple((n,)))
    elif how == "data":
        gas[name] = data


def huge_n(path, n: int, high_word=None, total=None) -> Path:
    """A small file whose consistent header claims ``n`` particles in chunked, unwritten data."""
    low, high = n % 2**32, n // 2**32
    with h5py.File(path, "w") as f:
        hdr = f.create_group("Header")
        hdr.attrs["BoxSize"] = np.array([1.0, 1.0, 1.0])
        nt = np.zeros(6, np.uint32 if total is None else np.asarray(total).dtype)
        nt[0] = low
        hdr.attrs["NumPart_Total"] = nt if total is None else total
        hw = np.zeros(6, np.uint32)
        hw[0] = high
        hdr.attrs["NumPart_Total_HighWord"] = hw if high_word is None else high_word
        hdr.attrs["Dimension"] = 1
        hdr.attrs["Flag_Entropy_ICs"] = 0
        gas = f.create_group("PartType0")
        for name, cols, dt in (("Coordinates", 3, "f8"), ("Velocities", 3, "f8"),
                               ("Masses", None, "f8"), ("SmoothingLength", None, "f8"),
                               ("InternalEnergy", None, "f8"), ("ParticleIDs", None, "i8")):
            shape = (n,) if cols is None else (n, cols)
            rows = max(1, min(n, 1024))
            chunks = (rows,) if cols is None else (rows, cols)
            gas.create_dataset(name, shape=shape, dtype=dt, chunks=chunks)
    return Path(path)


# ------------------------------------------------------------------ generators


def _mutate_copy(base, out, mutate) -> Path:
    shutil.copy(base, out)
    with h5py.File(out, "a") as f:
        mutate(f)
    return Path(out)


_ATTR_VALUES = ("abc", b"\xff\xfe", "", None, "<quad>", True, False, 1 + 2j, np.nan, np.inf,
                -np.inf, -1.0, 0.0, 1e308, 5e-324, -(2**40), 2**62, np.array([]),
                np.array([1.0, 2.0]), np.arange(7), np.arange(12).reshape(3, 4),
                np.array([(1.0, 2)], dtype=[("a", "f8"), ("b", "i4")])[0],
                np.array([True] * 6), np.array([1 + 1j] * 6), np.array([1.5] * 6),
                np.array(["x"] * 6).astype("S1"), h5py.Empty("f8"), np.float16(0.5),
                np.array([2**32] * 6, dtype=np.int64), np.array([-1] * 6))
_HEADER_ATTRS = ("Time", "BoxSize", "NumPart_Total", "NumPart_Total_HighWord", "Dimension",
                 "Flag_Entropy_ICs", "NumFilesPerSnapshot", "Code", "TimeStep", "ErrorCode",
                 "Integrator", "IntegerTime", "TimeLineBegin", "TimeLineEnd")
_UNIT_ATTRS = ("Unit mass in cgs (U_M)", "Unit length in cgs (U_L)", "Unit time in cgs (U_t)")
_DATASETS = ("Coordinates", "Velocities", "Masses", "SmoothingLength", "InternalEnergy",
             "ParticleIDs")


def _gen_bitflip(rng, base, out):
    data = bytearray(Path(base).read_bytes())
    top = min(len(data), 8192)
    for _ in range(int(rng.integers(1, 9))):
        data[int(rng.integers(0, top))] ^= 1 << int(rng.integers(0, 8))
    Path(out).write_bytes(bytes(data))
    return Path(out)


def _gen_truncate(rng, base, out):
    data = Path(base).read_bytes()
    Path(out).write_bytes(data[: int(rng.integers(0, len(data)))])
    return Path(out)


def _gen_structure(rng, base, out):
    choice = int(rng.integers(0, 6))
    name = _DATASETS[int(rng.integers(0, len(_DATASETS)))]

    def mutate(f):
        if choice == 0:
            replace_dataset(f, name, ("group", "datatype", "softloop", "dangling")[
                int(rng.integers(0, 4))])
        elif choice == 1:
            del f["PartType0"][name]
        elif choice == 2:
            top = ("PartType0", "Header")[int(rng.integers(0, 2))]
            del f[top]
            how = int(rng.integers(0, 4))
            if how == 0:
                f[top] = np.zeros(3)
            elif how == 1:
                f[top] = h5py.SoftLink(f"/{top}")
            elif how == 2:
                f[top] = np.dtype("i4")
        elif choice == 3:
            if "Units" in f:
                del f["Units"]
            f["Units"] = h5py.SoftLink("/Units")
        elif choice == 4:
            f["PartType1"] = h5py.SoftLink("/PartType0")
        else:
            del f["Header"]
            f["Header"] = h5py.SoftLink("/PartType0")
    return _mutate_copy(base, out, mutate)


def _gen_attribute(rng, base, out):
    group = "Units" if rng.random() < 0.2 else "Header"
    names = _UNIT_ATTRS if group == "Units" else _HEADER_ATTRS
    name = names[int(rng.integers(0, len(names)))]
    value = _ATTR_VALUES[int(rng.integers(0, len(_ATTR_VALUES)))]

    def mutate(f):
        if group == "Units" and "Units" not in f:
            f.create_group("Units")
            for nm in ("Unit mass in cgs (U_M)", "Unit length in cgs (U_L)",
                       "Unit time in cgs (U_t)", "Unit current in cgs (U_I)",
                       "Unit temperature in cgs (U_T)"):
                f["Units"].attrs[nm] = 1.0
        replace_attr(f, group, name, value)
    return _mutate_copy(base, out, mutate)


_DTYPES = ("f2", "i1", "u8", "c16", ">f8", ">i8", "S8", "quad", "compound", "bool", "f4")


def _gen_dtype(rng, base, out):
    name = _DATASETS[int(rng.integers(0, len(_DATASETS)))]
    kind = _DTYPES[int(rng.integers(0, len(_DTYPES)))]

    def mutate(f):
        old = f["PartType0"][name][()]
        if kind == "quad":
            replace_dataset(f, name, "quad")
            return
        if kind == "compound":
            data = np.zeros(old.shape[0], dtype=[("a", "f8"), ("b", "i4")])
        elif kind == "S8":
            data = old.astype("S8")
        elif kind == "bool":
            data = old != 0
        else:
            with np.errstate(all="ignore"):
                data = old.astype(kind)
        replace_dataset(f, name, "data", data)
    return _mutate_copy(base, out, mutate)


def _gen_huge_n(rng, base, out):
    choice = int(rng.integers(0, 4))
    if choice == 0:
        return huge_n(out, int(2 ** rng.uniform(20, 40)))
    if choice == 1:
        hw = np.zeros(6, np.int64)
        hw[0] = 2**32 * int(rng.integers(1, 4))
        return huge_n(out, 450, high_word=hw)
    if choice == 2:
        return huge_n(out, 450, total=np.array([450 + 1j, 0, 0, 0, 0, 0]))

    def mutate(f):
        nt = np.array(f["Header"].attrs["NumPart_Total"], dtype=np.int64)
        nt[0] = int(rng.choice([0, 1, 449, 451, 2**31, 2**32 - 1, 2**40]))
        f["Header"].attrs["NumPart_Total"] = nt
    return _mutate_copy(base, out, mutate)


_VALUES = (np.nan, np.inf, -np.inf, -1.0, 0.0, 5e-324, 1e308, -1e-300, 2.0, 1e-3)


def _gen_values(rng, base, out):
    choice = int(rng.integers(0, 3))

    def mutate(f):
        if choice == 0:
            name = _DATASETS[int(rng.integers(0, len(_DATASETS) - 1))]
            data = f["PartType0"][name][()]
            val = _VALUES[int(rng.integers(0, len(_VALUES)))]
            if rng.random() < 0.5:
                data[...] = val
            else:
                data.reshape(data.shape[0], -1)[int(rng.integers(0, data.shape[0])), 0] = val
            f["PartType0"][name][...] = data
        elif choice == 1:
            box = np.array([1.0, 1.0, 1.0]) * float(rng.choice([1e308, 1e-300, 2.0, 1e12]))
            f["Header"].attrs["BoxSize"] = box
        else:
            ids = f["PartType0"]["ParticleIDs"][()].astype(np.int64)
            ids[int(rng.integers(1, ids.size))] = ids[0] if rng.random() < 0.5 else -5
            replace_dataset(f, "ParticleIDs", "data", ids)
    return _mutate_copy(base, out, mutate)


GENERATORS = {"bitflip": _gen_bitflip, "truncate": _gen_truncate, "structure": _gen_structure,
              "attribute": _gen_attribute, "dtype": _gen_dtype, "huge_n": _gen_huge_n,
              "values": _gen_values}


# ------------------------------------------------------------------ the campaign


def classify(path, slow: float = 10.0) -> tuple[str, str]:
    """Read ``path`` with both readers; return (outcome, detail) of the worse of the two."""
    from jaxsph import io

    worst = ("accepted", "")
    for reader in (io.read_ics, io.read_snapshot):
        t0 = time.perf_counter()
        try:
            state, meta = reader(path)
            fields = state.to_numpy()
            n = fields["x"].shape[0]
            sane = (n > 0 and fields["x"].shape == (n, 3) and
                    all(np.all(np.isfinite(fields[k])) for k in ("x", "v", "m", "h", "u")) and
                    np.all(fields["m"] > 0) and np.all(fields["h"] > 0))
            outcome = ("accepted", "") if sane else ("escape", f"{reader.__name__}: insane")
        except io.ICError as err:
            msg = str(err)
            ok = "\n" not in msg and msg.startswith(os.fspath(path))
            outcome = ("rejected", msg) if ok else ("escape", f"bad message: {msg!r}")
        except Exception as err:  # noqa: BLE001 - the point of the harness
            outcome = ("escape", f"{reader.__name__}: {type(err).__name__}: {err}")
        if time.perf_counter() - t0 > slow:
            outcome = ("escape", f"{reader.__name__}: slow ({time.perf_counter() - t0:.1f} s)")
        rank = OUTCOMES.index
        if rank(outcome[0]) > rank(worst[0]):
            worst = outcome
    return worst


def _names_object(msg: str) -> bool:
    """Whether a rejection names an object of the file (or says the file is not HDF5)."""
    return "/" in msg or "not a readable HDF5 file" in msg


def campaign(per_class: int = 20, seed: int = 0, classes=CLASSES, keep=None,
             slow: float = 10.0) -> dict:
    """Generate ``per_class`` files of each class and classify them.

    Returns ``{class: {"inputs", "accepted", "rejected", "escape", "seconds",
    "escapes": [(file, detail), ...]}}``; the file names are those under ``keep``
    (a temporary directory, removed, when ``keep`` is None).
    """
    workdir = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="fuzz_ics_"))
    workdir.mkdir(parents=True, exist_ok=True)
    results = {}
    try:
        base = base_file(workdir / "base.hdf5")
        for ci, cls in enumerate(classes):
            rng = np.random.default_rng([seed, ci])
            row = dict(inputs=0, accepted=0, rejected=0, named=0, escape=0, seconds=0.0,
                       escapes=[])
            t0 = time.perf_counter()
            for k in range(per_class):
                out = workdir / f"{cls}_{k:05d}.hdf5"
                try:
                    GENERATORS[cls](rng, base, out)
                except Exception:  # noqa: BLE001 - h5py refused to write this mutation
                    continue
                outcome, detail = classify(out, slow=slow)
                row["inputs"] += 1
                row[outcome] += 1
                if outcome == "rejected":
                    row["named"] += _names_object(detail[len(os.fspath(out)):])
                if outcome == "escape":
                    row["escapes"].append((out.name, detail))
                elif not keep:
                    out.unlink()
            row["seconds"] = time.perf_counter() - t0
            results[cls] = row
    finally:
        if not keep:
            shutil.rmtree(workdir, ignore_errors=True)
    return results


def table(results: dict) -> str:
    """The campaign's figures as a Markdown table."""
    lines = ["| class | inputs | accepted | rejected | of which name an object | escapes "
             "| time (s) |", "|---|---:|---:|---:|---:|---:|---:|"]
    tot = dict(inputs=0, accepted=0, rejected=0, named=0, escape=0, seconds=0.0)
    for cls, r in results.items():
        lines.append(f"| {cls} | {r['inputs']} | {r['accepted']} | {r['rejected']} | "
                     f"{r['named']} | {r['escape']} | {r['seconds']:.1f} |")
        for k in tot:
            tot[k] += r[k]
    lines.append(f"| all | {tot['inputs']} | {tot['accepted']} | {tot['rejected']} | "
                 f"{tot['named']} | {tot['escape']} | {tot['seconds']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--long", action="store_true", help="the long campaign (5000 per class)")
    p.add_argument("--per-class", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--classes", default=",".join(CLASSES))
    p.add_argument("--keep", metavar="DIR", help="keep the generated files here")
    args = p.parse_args(argv)
    per = args.per_class or (5000 if args.long else 20)
    t0 = time.perf_counter()
    results = campaign(per, args.seed, tuple(args.classes.split(",")), args.keep)
    print(table(results))
    print(f"seed {args.seed}, {per} per class, {time.perf_counter() - t0:.1f} s wall")
    bad = [(cls, e) for cls, r in results.items() for e in r["escapes"]]
    for cls, (name, detail) in bad[:50]:
        print(f"ESCAPE {cls} {name}: {detail}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
