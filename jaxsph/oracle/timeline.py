"""The integer time line and the time bins (``docs/timebins.md`` §1–§2): C twin ``timeline.h``.

A run with time bins lives on ``MAX_TICKS`` = 2^57 integer ticks from
``time_begin`` (tick 0) to ``time_end`` (tick ``MAX_TICKS``); tick n is the time
``time_begin + n * tau`` with ``tau = (time_end - time_begin) / MAX_TICKS``. A
particle in bin b >= 1 takes steps of ``bin_step(b) = 2^(b+1)`` ticks on the
aligned intervals ``[k D, (k+1) D]``; bin 0 means "no step yet" (start-up).

Every function takes int64 arrays (or Python ints) and is jit-able; ticks are
exact. `choose_bins` is the bin rule of §2 in the equivalent integer form the C
engine uses.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

#: Largest time bin (SWIFT's ``num_time_bins``).
MAX_BIN = 56
#: Ticks on the time line, N_T = 2^(MAX_BIN + 1) (SWIFT's ``max_nr_timesteps``).
MAX_TICKS = 1 << (MAX_BIN + 1)
#: ``min_ngb`` of a particle without neighbours in a bin > 0 (bin of no neighbour).
NO_NEIGHBOUR_BIN = MAX_BIN + 1
#: Largest bin difference between neighbours the limiter and the neighbour rule allow.
NEIGHBOUR_MAX_DELTA_BIN = 2
#: ``dt / tau`` at or above this is taken as this before the conversion to int64
#: (dt_max = inf is allowed; the bin is capped at MAX_BIN afterwards).
TICKS_CLAMP = 1 << 62


def _i64(a):
    return jnp.asarray(a, jnp.int64)


def _concrete(*args):
    """Host float64 values of ``args`` where none is traced (else None): no program to compile."""
    if any(isinstance(a, jax.core.Tracer) for a in args):
        return None
    return [np.float64(np.asarray(a)) for a in args]


def time_base(time_begin, time_end):
    """Return tau, the time of one tick."""
    host = _concrete(time_begin, time_end)
    if host is not None:
        return (host[1] - host[0]) / float(MAX_TICKS)
    return (time_end - time_begin) / float(MAX_TICKS)


def tick_time(n, time_begin, time_end):
    """Return the time of tick ``n``: ``time_begin + n tau`` (the one formula both engines use)."""
    return time_begin + jnp.asarray(n, jnp.float64) * time_base(time_begin, time_end)


def bin_step(b):
    """Return the step of bin ``b`` in ticks: ``2^(b+1)`` for b >= 1, 0 for bin 0."""
    b = _i64(b)
    return jnp.where(b > 0, jnp.left_shift(_i64(1), jnp.maximum(b, 0) + 1), 0)


def bin_of_step(m):
    """Return ``floor(log2 m) - 1``: the bin whose step is the largest power of 2 <= m >= 1."""
    return _i64(62) - jax.lax.clz(_i64(m))


def max_active_bin(n):
    """Return the largest bin whose step divides tick ``n`` (MAX_BIN at tick 0)."""
    n = _i64(n)
    ctz = jax.lax.population_count((n & -n) - 1)
    return jnp.where(n == 0, MAX_BIN, ctz - 1)


def is_active(time_bin, n):
    """Return whether particles in ``time_bin`` end a step at tick ``n``."""
    return _i64(time_bin) <= max_active_bin(n)


def _safe_step(b):
    return jnp.maximum(bin_step(b), 1)


def step_begin(n, b):
    """Return the start of the step of bin b that contains tick n (``D floor((n-1)/D)``).

    At an aligned tick this is the step that *ends* at n (SWIFT's ``get_integer_time_begin``).
    """
    d = _safe_step(b)
    return d * jnp.floor_divide(_i64(n) - 1, d)


def step_end(n, b):
    """Return the end of the step of bin b that contains tick n (n itself when aligned)."""
    n, d = _i64(n), _safe_step(b)
    return jnp.where(n % d == 0, n, d * jnp.floor_divide(n, d) + d)


def next_end(n, b):
    """Return the first end of a bin-b step strictly after tick n."""
    d = _safe_step(b)
    return d * jnp.floor_divide(_i64(n), d) + d


def next_tick(n, time_bin):
    """Return the next tick of a run at tick n: the smallest `next_end` over the particles."""
    return jnp.min(next_end(n, time_bin))


def last_step_tick(n, time_bin):
    """Return the tick of the last step at or before tick n: the latest step start.

    Every particle's current step began at ``D floor(n / D)``; the particles of the
    last step began theirs there, the others earlier. An output drift between steps
    does not change it (the step log's ``dt`` and ``bin_min`` are measured from it).
    """
    d = _safe_step(time_bin)
    return jnp.max(d * jnp.floor_divide(_i64(n), d))


def ticks_of(dt, tau):
    """Return ``trunc(dt / tau)`` as int64, as ``dt * (1/tau)``, clamped (`TICKS_CLAMP`)."""
    m = dt * (1.0 / tau)
    m = jnp.where(m >= float(TICKS_CLAMP), float(TICKS_CLAMP), m)
    return jnp.asarray(jnp.trunc(m), jnp.int64)


def choose_bins(dt, tau, b_old, min_ngb, n):
    """Return the new bins of particles with time steps ``dt`` at tick n (``timebins.md`` §2).

    In bin form: ``b = min(bin(m), min_ngb + 2)``, at most one bin up from a bin
    > 0 (a step at most doubles), at most `MAX_BIN`, and not up at all unless
    the new step divides n. A result below 1 (fewer than 4 ticks) is returned
    as is; the caller fails on it.

    Parameters
    ----------
    dt : array
        Time steps the particles ask for (> 0; may be inf).
    tau : float
        Time of one tick.
    b_old, min_ngb : array of int
        Current bins and the neighbour bins of the force loop.
    n : int64 scalar
        Current tick.

    Returns
    -------
    array of int64
        New bins.
    """
    m = ticks_of(dt, tau)
    b = jnp.where(m >= 1, bin_of_step(jnp.maximum(m, 1)), 0)
    b = jnp.minimum(b, _i64(min_ngb) + NEIGHBOUR_MAX_DELTA_BIN)
    b_old = _i64(b_old)
    b = jnp.where(b_old > 0, jnp.minimum(b, b_old + 1), b)
    b = jnp.minimum(b, MAX_BIN)
    return jnp.where((b > b_old) & (b > max_active_bin(n)), b_old, b)


def output_tick(t_out, time_begin, time_end):
    """Return the tick of an output time: ``trunc((t_out - time_begin) / tau)``.

    Concrete arguments are evaluated on the host in the same float64 operations
    (a numpy int64; nothing to compile), traced ones as a jax int64.
    """
    host = _concrete(t_out, time_begin, time_end)
    if host is not None:
        m = (host[0] - host[1]) / time_base(host[1], host[2])
        if np.isfinite(m) and abs(m) < 2.0 ** 62:
            return np.int64(np.trunc(m))
    return jnp.asarray(jnp.trunc((t_out - time_begin) / time_base(time_begin, time_end)),
                       jnp.int64)


def output_velocity(v_full, a_hydro, time_bin, n_out, tau):
    """Velocities a snapshot at tick n_out holds (``timebins.md`` §7).

    ``v_full + a (n_out - c) tau`` with ``c = floor((step_begin + step_end) / 2)``
    of each particle's step at n_out.
    """
    c = jnp.floor_divide(step_begin(n_out, time_bin) + step_end(n_out, time_bin), 2)
    dt = jnp.asarray(_i64(n_out) - c, jnp.float64) * tau
    return v_full + a_hydro * dt[:, None]
