#!/usr/bin/env python3
"""A deliberately wrong SPH engine, for the tests of ``jaxsph crosscheck --engine-cmd``.

It is the oracle with one planted bug in one loop, behind the command line of an
external engine (reads SWIFT-format ICs, writes SWIFT-format snapshots):

- ``--bug kernel-norm``: the density loop's kernel normalisation is 1 % too large
  (rho and d rho / dh x 1.01; the h solve, which counts neighbours, is untouched);
- ``--bug no-viscosity``: the force loop has no artificial viscosity term (alpha = 0).

    wrong_engine.py --bug BUG --ics FILE --t-end T --out DIR [--dt-max DT]
                    [--h-tolerance TOL]
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # a checkout without install

BUGS = ("kernel-norm", "no-viscosity")
#: The kernel-norm bug's factor.
NORM_ERROR = 1.01


def plant(bug: str, params):
    """Plant ``bug``; return the parameters the engine runs with."""
    if bug == "no-viscosity":
        return params.replace(alpha=0.0)
    from jaxsph.oracle import ghost

    right = ghost.density_loop

    def wrong(*args, **kwargs):
        out = dict(right(*args, **kwargs))
        out["rho"] = out["rho"] * NORM_ERROR
        out["rho_dh"] = out["rho_dh"] * NORM_ERROR
        return out

    ghost.density_loop = wrong
    return params


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bug", choices=BUGS, required=True)
    ap.add_argument("--ics", required=True)
    ap.add_argument("--t-end", type=float, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--dt-max", type=float, default=float("inf"))
    ap.add_argument("--h-tolerance", type=float, default=None)
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsph import io, simulate
    from jaxsph.oracle.state import Params

    state, meta = io.read_ics(args.ics)
    params = Params(dim=int(meta["dim"]), box=tuple(float(b) for b in meta["box"]),
                    dt_max=args.dt_max)
    if args.h_tolerance is not None:
        params = params.replace(h_tolerance=args.h_tolerance)
    params = plant(args.bug, params)
    simulate.run(state, params, engine="jax", t_end=args.t_end, snapshots=2,
                 outdir=Path(args.out), units=meta.get("units"), progress=False,
                 time_end=args.t_end)
    return 0


if __name__ == "__main__":
    sys.exit(main())
