"""The oracle's physics: pure, jit-able functions of a `State` (no host code).

One file per piece, named as its C twin in ``reference_c/src``:

==============  ==================================================  =====================
module          what it holds                                       C twin
==============  ==================================================  =====================
``state``       `State`, `Params` (with the run-parameter           ``part.h``, ``refsph.h``
                defaults), `ErrorCode`
``kernels``     cubic spline and Wendland C2, gamma_K               ``kernel.h``
``iact``        the density and force pair terms                    ``iact.h``
``hydro``       equation of state, end density, prepare/end force   ``hydro.h``
``grid``        `CellGrid`, `Level`: the static shape of the search ``space.h``
``cells``       nested cell grids and neighbour tables              ``space.c``, ``cell.c``
``bitselect``   the first K set bits of packed masks (the build)
``pairs``       pair geometry over the tables, `rowwise` sums       (the runners' caches)
``density``     the density loop                                    ``runner_density.c``
``ghost``       the h solve, end density, prepare force             ``runner_ghost.c``
``force``       the force loop, end force                           ``runner_force.c``
``integrate``   kicks, drift, time step, `step`, `evolve`           ``runner_kick_drift.c``,
                                                                    ``engine.c``
``brute``       O(N²) twins of the loops (tests)                    ``naive.c``
==============  ==================================================  =====================

The host side (capacities, overflow repair, error messages, running to a time)
is `jaxsph.driver`.
"""
