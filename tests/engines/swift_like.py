#!/usr/bin/env python3
"""A stand-in for SWIFT in the tests: ``swift_like.py [--bug BUG] PARAMS.yml``.

It reads a SWIFT parameter file as SWIFT does (sections, ``name: value``, comments),
and runs `refsph` with what the file says (ICs, time_end, dt_min/dt_max, h_tolerance,
eta, CFL, alpha, snapshots into subdir/basename), so that the ``{params}`` file of
``jaxsph crosscheck --engine-cmd`` is tested for what it holds. The refsph program is
``$JAXSPH_REFSPH_BIN``.
"""

import os
import subprocess
import sys


def read_yaml(path) -> dict:
    """SWIFT's parameter format: ``Section:`` lines, then indented ``name: value`` lines."""
    out, section = {}, None
    for raw in open(path):
        line = raw.split("#", 1)[0].rstrip()
        if not line.strip():
            continue
        name, _, value = line.strip().partition(":")
        if not raw.startswith(" "):
            section = name
            out[section] = {}
        else:
            out[section][name] = value.strip()
    return out


def main(argv) -> int:
    p = read_yaml(argv[-1])
    ti, sph, snaps = p["TimeIntegration"], p["SPH"], p["Snapshots"]
    outdir = snaps.get("subdir", ".")
    os.makedirs(outdir, exist_ok=True)
    sets = {"eta": sph["resolution_eta"], "cfl": sph["CFL_condition"],
            "h_tolerance": sph["h_tolerance"], "alpha": sph["viscosity_alpha"],
            "max_volume_change": sph["max_volume_change"], "dt_min": ti["dt_min"],
            "dt_max": ti["dt_max"], "max_h_iterations": sph["max_ghost_iterations"]}
    cmd = [os.environ["JAXSPH_REFSPH_BIN"], "--ics", p["InitialConditions"]["file_name"],
           "--t-end", ti["time_end"], "--out", outdir, "--quiet", "--output-precision",
           "float32"]
    for k, v in sets.items():
        cmd += ["--set", f"{k}={v}"]
    return subprocess.run(cmd).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
