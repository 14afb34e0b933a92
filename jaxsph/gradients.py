"""The differentiable oracle: gradients through the h solve, many steps, parameters, ensembles.

Everything here composes the pure, fixed-capacity pieces of `jaxsph.oracle.integrate`
(`initialise`, `step`, `evolve`) so that ``jax.grad``, ``jax.jvp``,
``jax.vmap`` and ``jax.jit`` apply to a whole run. ``docs/gradients.md`` is the
user's guide; the choices are:

h solve (``ghost.solve_h``)
    The forward solve is the safeguarded Newton loop of ``docs/conventions.md``
    (a ``lax.while_loop`` on ``stop_gradient`` inputs); its derivative comes from
    the implicit function theorem through ``jax.lax.custom_root``:
    ``dh_i = -(∂F_i/∂θ) dθ / (∂F_i/∂h_i)`` with ``F_i = h_i^d n_i(h_i) - η^d``
    (F_i depends on h_i alone, so the tangent solve is a division). No iteration
    is unrolled or differentiated; the derivative does not depend on the first
    guess. Forward and reverse mode both work. Particles pinned at ``h_min`` /
    ``h_max`` (or unconverged, which raises) get ``dh = 0``.

Time step: fixed
    A differentiated run takes a *fixed* ``dt`` given by the caller (e.g.
    `fixed_dt`: a safety factor times the CFL step of the initial state, chosen
    on the host). ``dt`` enters the step arithmetic exactly, so it may itself be
    a traced value and ``d/d dt`` is exact. The CFL step is still computed
    (``state.dt``) but not used; check ``final.dt >= dt`` (`check`, with
    ``dt=``) to know the fixed step stayed stable.

Neighbour structure: piecewise constant, capacities fixed outside
    Every step rebuilds its neighbour table, as the forward oracle does, but
    from ``stop_gradient`` positions and search radii into static capacities
    (`cells.CellGrid`) measured once on the host by `plan`, which runs
    the whole run forward (undifferentiated) and reallocates until no step
    overflows. The integer table carries no derivative; derivatives flow through
    the pair geometry ``x_i - x_j``. The tables hold every pair within the search
    radius ``S > gamma_K h``, and the kernel and its derivative vanish at the
    support edge, so a pair entering or leaving a table contributes nothing:
    the differentiated map is the smooth SPH map, not an artefact of the
    table. Error bits (overflow, unconverged h, non-finite) are carried in the
    returned `integrate.StepDiag`; `check` raises on them after the call.

Rematerialisation
    `evolve` (used by `simulate`) is `integrate.evolve` with `REVERSE_MODE`
    checkpointing: each step under ``jax.checkpoint`` with
    `step_policy` (integer results, the neighbour tables and the named h-solve
    results kept, floating-point internals recomputed), and above
    16 steps blocks of about sqrt(n) steps checkpointed
    too, so reverse mode stores O(sqrt(n)) states plus one block's tables and
    one step's internals. In the grids `plan` returns, levels of more than
    `GRADIENT_ROW_CHUNK_PAIRS` pairs are applied in rematerialised row chunks
    (`cells.CellGrid.row_chunk_pairs`, `pairs.rowwise`), so a step's
    internals are one chunk's (``benchmarks/RESULTS.md`` "Gradients (issue 5)").

Case and parameter builders
    `case_builder` maps the case floats (Sod ``rho_L v_L P_L rho_R v_R P_R``,
    Sedov ``E0 rho0 P0``, and ``gamma eta alpha cfl``...) to ``(State, Params)``
    through `cases.build_ics`, whose arithmetic runs on tracers; positions stay
    the fixed lattice. `arrays_builder` does the same for the initial arrays
    ``x v u m`` of a given state and any `Params` float.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxsph import cases, driver
from jaxsph.oracle import cells, ghost, integrate
from jaxsph.oracle.state import ErrorCode, Params, State

#: `capacities.allocate` settings for differentiated runs: a wider search radius (the
#: h solve rarely needs the in-step rebuild) and more capacity head-room.
ALLOCATE_DEFAULTS = dict(search_margin=1.3, capacity_factor=1.5)
#: `cells.CellGrid.row_chunk_pairs` of the grids `plan` returns: in reverse mode each
#: row chunk is rematerialised, so a step's backward pass holds one chunk's pair
#: terms (about 210 float arrays of chunk rows x K). Smaller than the forward
#: default `cells.ROW_CHUNK_PAIRS`, whose chunks a gradient would hold ~200 copies of.
GRADIENT_ROW_CHUNK_PAIRS = 1 << 21
#: Names of the Sod state floats `case_builder` accepts (left/right (rho, v, P)).
SOD_FLOATS = ("rho_L", "v_L", "P_L", "rho_R", "v_R", "P_R")
#: Sedov floats `case_builder` accepts.
SEDOV_FLOATS = ("E0", "rho0", "P0")
#: Differentiable fields of a state `arrays_builder` accepts.
ARRAY_FIELDS = ("x", "v", "u", "m")


# ---------------------------------------------------------------------------
# Host side: capacities, time step, error checks


def _concrete(tree):
    return jax.tree_util.tree_map(
        lambda a: np.asarray(jax.lax.stop_gradient(a)) if isinstance(a, jax.Array) else a, tree)


def fixed_dt(state: State, params: Params, safety: float = 0.5) -> float:
    """Return a fixed step for a differentiated run: ``safety`` x the initial CFL step (host).

    Parameters
    ----------
    state : State
        Initial conditions (initialised here if ``state.dt`` is not set).
    params : Params
        Run parameters.
    safety : float
        Factor on the CFL/h-change step (``docs/conventions.md`` "Time step").

    Returns
    -------
    float
        The step size.
    """
    state = _concrete(state)
    if not np.isfinite(float(state.dt)):
        state = driver.initialise(state, params)
    return float(safety) * float(state.dt)


class Plan(NamedTuple):
    """What a differentiated run needs from the host: a fixed step and static capacities.

    Attributes
    ----------
    dt : float
        Fixed step size.
    grid : cells.CellGrid
        Capacities under which the forward run recorded no error.
    """

    dt: float
    grid: cells.CellGrid


def plan(state: State, params: Params, n_steps: int, dt=None, *, safety: float = 0.5,
         initialise: bool = True, grid: cells.CellGrid | None = None,
         **allocate_kwargs) -> Plan:
    """Measure a fixed step and capacities that hold for a whole run (host, no derivatives).

    Runs the initialisation and the ``n_steps`` steps forward (jitted, no
    derivatives), reallocating and redoing on any overflow, until one grid
    serves every step. Pass ``plan.dt`` and ``plan.grid`` to `simulate`. The
    grid returned applies levels of more than `GRADIENT_ROW_CHUNK_PAIRS` pairs in
    row chunks (``row_chunk_pairs``), for reverse mode's memory; a forward-only
    run is faster with ``plan.grid.replace(row_chunk_pairs=cells.ROW_CHUNK_PAIRS)``
    (the same values).

    Parameters
    ----------
    state : State
        Initial conditions (concrete values).
    params : Params
        Run parameters.
    n_steps : int
        Number of steps the differentiated run will take.
    dt : float, optional
        Its fixed step size; by default ``safety`` times the CFL step of the
        initialised state (``docs/conventions.md`` "Time step").
    safety : float
        Factor on the initial CFL step when ``dt`` is None.
    initialise : bool
        Whether the run starts with `integrate.initialise` (as `simulate`).
    grid : cells.CellGrid, optional
        Starting capacities; measured with `ALLOCATE_DEFAULTS` when omitted.
    **allocate_kwargs
        Passed to `capacities.allocate` (``search_margin``, ``capacity_factor``,
        ``max_levels``, ...), overriding `ALLOCATE_DEFAULTS`.

    Returns
    -------
    Plan
        ``(dt, grid)``.

    Raises
    ------
    RuntimeError
        The forward run fails for a reason a reallocation cannot fix
        (unconverged h, non-finite values), or the fixed dt exceeds the CFL step
        of the final state.
    """
    state, params = _concrete(state), _concrete(params)
    driver.check_input(state, params, values=True)
    kwargs = {**ALLOCATE_DEFAULTS, **allocate_kwargs}
    if grid is None:
        grid = driver.allocate(state, params, **kwargs)
    for _ in range(driver.MAX_REDO):
        before = grid
        start = state
        if initialise:
            start, _, grid = driver.drive(functools.partial(driver.initialise_jit, state, params),
                                          state, params, grid, **kwargs)
        if dt is None:
            dt = float(safety) * float(start.dt)
        final = start
        if int(n_steps) > 0:
            final, _, grid = driver.drive(
                functools.partial(driver.evolve_jit, start, params, int(n_steps),
                                  jnp.asarray(dt, jnp.float64)),
                start, params, grid, **kwargs)
        if grid == before:
            if float(dt) > float(final.dt):
                raise RuntimeError(f"fixed dt = {float(dt)!r} exceeds the CFL step "
                                   f"{float(final.dt)!r} of the final state: take a smaller dt")
            return Plan(dt=float(dt), grid=grid.replace(row_chunk_pairs=min(
                grid.row_chunk_pairs, GRADIENT_ROW_CHUNK_PAIRS)))
    raise RuntimeError("capacities did not settle after "
                       f"{driver.MAX_REDO} reallocations")  # pragma: no cover


def error_names(err: int) -> list[str]:
    """Names of the `ErrorCode` bits set in ``err``."""
    return [e.name for e in ErrorCode if e and int(err) & e]


def check(diag: integrate.StepDiag, state: State | None = None, params: Params | None = None,
          dt=None) -> None:
    """Raise if a differentiated call recorded an error (host; batched diags are ORed).

    Parameters
    ----------
    diag : integrate.StepDiag
        The diagnostics `simulate` returned (possibly with a batch axis).
    state : State, optional
        The final state (unbatched): names the particles of an error, and with
        ``dt`` checks the fixed step against its CFL step.
    params : Params, optional
        Parameters, for the messages.
    dt : float, optional
        The fixed step of the run: raise if it exceeds the final state's CFL step.

    Raises
    ------
    RuntimeError
        On any error bit (capacity overflow: rerun `plan` for this input).
    """
    err = int(np.bitwise_or.reduce(np.ravel(np.asarray(jax.device_get(diag.error)))))
    if err:
        if state is not None and np.ndim(state.error) == 0:
            driver.check_errors(_concrete(state), _concrete(diag), params)
        raise RuntimeError(f"differentiated run failed ({', '.join(error_names(err))}); "
                           "for a capacity overflow rerun gradients.plan on this input")
    if state is not None and dt is not None:
        want = float(np.min(np.asarray(jax.device_get(state.dt))))
        if float(dt) > want:
            raise RuntimeError(f"fixed dt = {float(dt)!r} exceeds the final state's CFL step "
                               f"{want!r}: take a smaller dt")


# ---------------------------------------------------------------------------
# Pure, differentiable runs


def simulate(state: State, params: Params, n_steps: int, dt, grid: cells.CellGrid, *,
             initialise: bool = True):
    """Initialise (optionally) and take ``n_steps`` KDK steps at fixed dt; differentiable.

    Pure and jit-compatible (``n_steps`` and ``grid`` static): ``jax.grad``,
    ``jax.jvp`` and ``jax.vmap`` apply with respect to every float leaf of
    ``state`` and ``params`` and to ``dt``. Steps are rematerialised (`evolve`).

    Parameters
    ----------
    state : State
        Initial conditions; with ``initialise=True`` (the default, needed for
        derivatives with respect to the initial arrays) its derived fields are
        recomputed from ``x v u m`` and its ``h`` is only the h solve's first guess.
    params : Params
        Run parameters.
    n_steps : int
        Number of steps (static).
    dt : float or scalar array
        Fixed step size (see the module docstring).
    grid : cells.CellGrid
        Capacities from `plan`.
    initialise : bool
        Run `integrate.initialise` first.

    Returns
    -------
    final : State
        State after ``n_steps`` steps (its ``dt`` is the CFL step it asks for).
    diag : integrate.StepDiag
        Merged diagnostics of every loop; pass to `check`.
    """
    if dt is None:
        raise ValueError("dt is None: a differentiated run takes a fixed dt "
                         "(see jaxsph.gradients.fixed_dt)")
    dt = jnp.asarray(dt, jnp.float64)
    diag = integrate.StepDiag.zero(state.x.shape[0], grid.n_levels)
    if initialise:
        state, diag = integrate.initialise(state, params, grid)
    if int(n_steps) > 0:
        state, d = evolve(state, params, int(n_steps), dt, grid)
        diag = diag.merge(d)
    return state, diag


#: What `step_policy` keeps by name: the neighbour tables and the h solve's results.
SAVED_NAMES = (cells.TABLES_NAME, ghost.H_SOLVE_NAME)


def _is_discrete(aval) -> bool:
    dtype = getattr(aval, "dtype", None)
    return dtype is not None and (jnp.issubdtype(dtype, jnp.integer) or dtype == jnp.bool_)


def step_policy(prim, *avals, **params) -> bool:
    """Checkpoint policy of one step: keep integer results and the h solve's results.

    Saved:

    * the outputs of operations whose inputs are all integers or booleans
      (neighbour tables, sort orders, cell indices, masks), which carry no
      derivative: the step's recomputation in the backward pass skips the
      neighbour search;
    * the values named `SAVED_NAMES` (`jax.ad_checkpoint.checkpoint_name`): the
      tables `cells.build` returns and the results of the h solve's Newton loop
      (`ghost.H_SOLVE_NAME`: converged h, root mask, diagnostics). JAX stages a
      ``while`` loop into the backward pass whatever a policy says of its
      outputs; with these names the loop is dead code there and only the
      implicit derivative's one evaluation remains.

    Every other floating-point intermediate is recomputed. Keeping the names
    alone (recomputing the integer results) would save memory, but it gave
    reverse-mode derivatives that disagree with forward mode through 100 steps
    of sod_1d (197.1 against 197.6 along P_L), so
    the integer results stay.
    """
    if prim.name == "name":
        return params.get("name") in SAVED_NAMES
    return bool(avals) and all(_is_discrete(a) for a in avals)


#: `integrate.evolve` checkpointing of a differentiated run: `step_policy` per step,
#: each step alone up to 16 steps (O(n) saved states, each far smaller than one
#: step's pair data), two levels beyond (O(sqrt n)).
REVERSE_MODE = integrate.Checkpointing(policy=step_policy, single_level_max_steps=16,
                                       prevent_cse=False)


def evolve(state: State, params: Params, n_steps: int, dt, grid: cells.CellGrid):
    """``n_steps`` fixed-dt steps, rematerialised for reverse mode (jit-compatible, pure).

    `integrate.evolve` with `REVERSE_MODE`: each step is a ``jax.checkpoint``
    with `step_policy` (its neighbour tables kept, its floating-point internals
    recomputed); above 16 steps, blocks of about sqrt(n) steps are checkpointed
    too (saving only the block's first state), so the memory of the backward
    pass grows like sqrt(n) states plus one block's tables and one step's
    internals, at the price of one more forward evaluation.

    Parameters
    ----------
    state : State
        Initialised state.
    params : Params
        Run parameters.
    n_steps : int
        Number of steps (static).
    dt : float scalar
        Fixed step size.
    grid : cells.CellGrid
        Static capacities.

    Returns
    -------
    state : State
        State after ``n_steps``.
    diag : integrate.StepDiag
        Merged diagnostics.
    """
    return integrate.evolve(state, params, int(n_steps), jnp.asarray(dt, jnp.float64), grid,
                            REVERSE_MODE)


def final_state_fn(build: Callable, n_steps: int, dt, grid: cells.CellGrid, *,
                   initialise: bool = True, jit: bool = True) -> Callable:
    """Compose a builder with `simulate`: ``f(*args, **kw) -> (final State, StepDiag)``.

    Parameters
    ----------
    build : callable
        ``build(*args, **kw) -> (State, Params)``, e.g. from `case_builder` or
        `arrays_builder`.
    n_steps : int
        Number of steps.
    dt : float
        Fixed step size (closed over as a constant; pass it through ``build``
        arguments instead to differentiate with respect to it).
    grid : cells.CellGrid
        Capacities from `plan`.
    initialise : bool
        As in `simulate`.
    jit : bool
        Return the function under ``jax.jit``.

    Returns
    -------
    callable
        Differentiable in every float argument of ``build``.
    """
    def f(*args, **kwargs):
        state, params = build(*args, **kwargs)
        return simulate(state, params, n_steps, dt, grid, initialise=initialise)

    return jax.jit(f) if jit else f


def loss_fn(build: Callable, objective: Callable, n_steps: int, dt, grid: cells.CellGrid, *,
            initialise: bool = True) -> Callable:
    """``loss(*args, target=None) -> (objective(final, target), diag)``, for ``has_aux``.

    Parameters
    ----------
    build : callable
        ``build(*args) -> (State, Params)``.
    objective : callable
        ``objective(final_state, target) -> scalar``.
    n_steps, dt, grid, initialise
        As in `final_state_fn`.

    Returns
    -------
    callable
        Use with ``jax.value_and_grad(loss, has_aux=True)`` or `value_and_grad`.
    """
    def loss(*args, target=None):
        final, diag = simulate(*build(*args), n_steps, dt, grid, initialise=initialise)
        return objective(final, target), diag

    return loss


def value_and_grad(loss: Callable, argnums=0) -> Callable:
    """Jitted ``jax.value_and_grad(loss, has_aux=True)`` that checks the diagnostics (host).

    Parameters
    ----------
    loss : callable
        ``loss(*args, **kw) -> (scalar, StepDiag)`` (`loss_fn`).
    argnums : int or tuple of int
        Arguments to differentiate.

    Returns
    -------
    callable
        ``(value, grads) = f(*args, **kw)``; raises like `check` on an error bit.
    """
    vg = jax.jit(jax.value_and_grad(loss, argnums=argnums, has_aux=True))

    @functools.wraps(loss)
    def f(*args, **kwargs):
        (value, diag), grads = vg(*args, **kwargs)
        check(diag)
        return value, grads

    return f


def ensemble(fun: Callable, in_axes=0) -> Callable:
    """``jax.jit(jax.vmap(fun, in_axes))``: a batch of runs in one compiled call.

    Works with `final_state_fn` (``jit=False``), `loss_fn`, or their gradients;
    e.g. ``ensemble(final_state_fn(case_builder("sod_1d"), 100, dt, grid,
    jit=False))(P_L=jnp.linspace(0.8, 1.2, 8))``. The capacities must hold for
    every member (call `plan` on the extreme ones); `check` ORs the
    members' error bits.
    """
    return jax.jit(jax.vmap(fun, in_axes=in_axes))


# ---------------------------------------------------------------------------
# Differentiable builders


def arrays_builder(state: State, params: Params) -> Callable:
    """``build(x=None, v=None, u=None, m=None, **param_floats) -> (State, Params)``.

    Replaces the given initial arrays of ``state`` and float parameters of
    ``params``; what is not given keeps its value.

    Parameters
    ----------
    state : State
        Template (ids, h first guess, the arrays not replaced).
    params : Params
        Template parameters.

    Returns
    -------
    callable
        Differentiable in every argument.
    """
    def build(x=None, v=None, u=None, m=None, **param_floats):
        unknown = set(param_floats) - set(params.float_names)
        if unknown:
            raise TypeError(f"unknown parameter(s): {', '.join(sorted(unknown))}; "
                            f"floats are {', '.join(params.float_names)}")
        fields = {k: a for k, a in zip(ARRAY_FIELDS, (x, v, u, m)) if a is not None}
        return state.replace(**fields), params.replace(**param_floats)

    return build


def case_builder(name: str, size: str = "ci", **fixed) -> Callable:
    """Return a built-in case as a differentiable function of its floats (`cases.build_ics`).

    Parameters
    ----------
    name : str
        Case name (``sod_1d`` ... ``sedov_3d``).
    size : str
        ``"ci"`` or ``"full"`` (ignored with ``n=``).
    **fixed
        Overrides fixed for every call (``n``, ``kernel``, ``h_tolerance``,
        ``n_hot``, ...), as for `cases.build_ics`.

    Returns
    -------
    callable
        ``build(**floats) -> (State, Params)`` (uninitialised state: use
        `simulate` with ``initialise=True``). Floats: Sod `SOD_FLOATS`, Sedov
        `SEDOV_FLOATS`, and the `Params` floats of `cases.PARAM_OVERRIDES`
        (``gamma eta alpha cfl ...``); any may be a JAX tracer (grad, jvp, vmap).
        ``build.defaults`` holds the case's values and ``build.info`` its
        `cases.CaseInfo`.
    """
    case = cases.get_case(name)
    _, base_params, info = cases.build_ics(name, size=size, **fixed)
    allowed = set(cases.PARAM_OVERRIDES) - {"kernel", "max_h_iterations"}
    if case.kind == "sod":
        (rl, vl, pl), (rr, vr, pr) = info.reference["left"], info.reference["right"]
        defaults = dict(zip(SOD_FLOATS, (rl, vl, pl, rr, vr, pr)))
    else:
        defaults = {k: info.reference[k] for k in SEDOV_FLOATS}
    defaults.update({k: getattr(base_params, k) for k in ("gamma", "eta", "alpha", "cfl")})
    names = set(defaults) | allowed

    def build(**floats):
        unknown = set(floats) - names
        if unknown:
            raise TypeError(f"unknown float(s) for {name}: {', '.join(sorted(unknown))}; "
                            f"allowed: {', '.join(sorted(names))}")
        over = dict(fixed)
        if case.kind == "sod":
            vals = {k: floats.pop(k, defaults[k]) for k in SOD_FLOATS}
            over["left"] = (vals["rho_L"], vals["v_L"], vals["P_L"])
            over["right"] = (vals["rho_R"], vals["v_R"], vals["P_R"])
        over.update(floats)
        state, params, _ = cases.build_ics(name, size=size, **over)
        return state, params

    build.defaults = defaults
    build.info = info
    return build
