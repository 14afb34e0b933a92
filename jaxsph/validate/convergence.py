"""Convergence study of ``jaxsph validate --all``: L1 norms against resolution.

``sod_1d`` runs at four resolutions, ``sod_3d`` and ``sedov_3d`` at two, each to
its end time; the L1 norms of each run against the exact solution and the
least-squares order ``p`` of ``L1 ∝ n^-p`` go into ``validation/RESULTS.md``.

The study runs on one engine (the C engine by default: it is the faster, and the
lockstep cross-check pins it to the oracle to 1e-10 per step, so its norms are the
oracle's to well below the digits quoted). SPH Sod norms converge at about first
order in the smooth parts and slower across the discontinuities; Sedov's L1(ρ)
converges slowly because the shock is spread over ~2 h at every resolution.
"""

from __future__ import annotations

import dataclasses
import time

from jaxsph.validate.norms import convergence_order
from jaxsph.validate.runs import exact_problem, measure, run_case

#: Resolutions ``n`` of each study (particles per unit length of the dense lattice).
#: Sod 1D needs n divisible by 8 (its n/8 right side), 3D Sod by 4 (BCC n/4 cells).
STUDY = {
    "sod_1d": (104, 200, 400, 800),
    "sod_3d": (16, 32),
    "sedov_3d": (16, 32),
}


@dataclasses.dataclass
class Study:
    """One case's convergence study."""

    case: str
    engine: str
    resolutions: tuple[int, ...]
    n_particles: list[int]
    norms: dict[str, list[float]]
    orders: dict[str, float]
    wall: float


def run_study(case: str, engine: str = "c", resolutions=None, threads: int = 1,
              progress: bool = False) -> Study:
    """Run ``case`` at each resolution and fit the order of every L1 norm.

    Parameters
    ----------
    case : str
        A case of `STUDY` (any Sod or Sedov case works with explicit resolutions).
    engine : {"c", "jax"}
        Which engine runs the study.
    resolutions : sequence of int, optional
        Values of ``n``; default `STUDY` [case].
    threads : int
        C engine threads.
    progress : bool
        Progress bars.

    Returns
    -------
    Study
    """
    resolutions = tuple(resolutions or STUDY[case])
    t0 = time.perf_counter()
    norms: dict[str, list[float]] = {}
    counts = []
    for n in resolutions:
        result, info = run_case(case, engine, "ci", threads, "symmetric", progress, n=n)
        final = result.state.to_numpy()
        m = measure(final, exact_problem(info, result.t))
        keys = ("l1_rho", "l1_pressure", "l1_v") if info.kind == "sod" else ("l1_rho",)
        for k in keys:
            norms.setdefault(k, []).append(float(m[k]))
        counts.append(int(final["m"].size))
    orders = {k: convergence_order(resolutions, e) for k, e in norms.items()}
    return Study(case, engine, resolutions, counts, norms, orders,
                 time.perf_counter() - t0)


def markdown(studies) -> list[str]:
    """Return the Markdown lines of the convergence section.

    Parameters
    ----------
    studies : list of Study

    Returns
    -------
    list of str
    """
    lines = ["## Convergence", "",
             "L1 norms against the exact solution at each resolution n (particles per "
             "unit length of the dense lattice) and the least-squares order p of "
             "L1 ∝ n^-p.", "",
             "| case | engine | n | N | L1 norms | wall (s) |", "|---|---|---|---|---|---|"]
    for s in studies:
        for i, n in enumerate(s.resolutions):
            norms = ", ".join(f"{k} {e[i]:.3e}" for k, e in s.norms.items())
            wall = f"{s.wall:.1f}" if i == 0 else ""
            lines.append(f"| {s.case} | {s.engine} | {n} | {s.n_particles[i]} | {norms} "
                         f"| {wall} |")
        orders = ", ".join(f"{k} {p:.2f}" for k, p in s.orders.items())
        lines.append(f"| {s.case} | {s.engine} | fitted order | | {orders} | |")
    return lines + [""]
