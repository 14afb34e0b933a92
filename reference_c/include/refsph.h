/**
 * @file refsph.h
 * @brief Public C API of the refsph task-based SPH engine (the only public header).
 *
 * The engine implements SWIFT's Minimal SPH (equations.md) on a cell grid with
 * tasks, dependencies and conflicts (docs/how-it-works.md §6). All functions that can fail
 * return an int status (REFSPH_OK = 0 on success) and keep a message that
 * refsph_errmsg() returns; none calls exit(), abort() or prints.
 *
 * Field names are those of docs/conventions.md and jaxsph/state.py:
 * id x v m h u rho rho_dh wcount wcount_dh div_v rot_v pressure soundspeed
 * f_gradh balsara a_hydro u_dt h_dt v_sig, and v_full u_full time_bin.
 * "v" and "u" are the predicted velocity and energy (what the loops read), "v_full"
 * and "u_full" the full-step ones that the kicks advance (equal between global steps);
 * "time_bin" is an integer 0 .. 56, passed as doubles.
 */
#ifndef REFSPH_H
#define REFSPH_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Status codes (names: refsph_status_name(), count: refsph_status_count()). */
enum refsph_status {
  REFSPH_OK = 0,      /*!< success */
  REFSPH_EINVAL = 1,  /*!< invalid argument or input data */
  REFSPH_ENOMEM = 2,  /*!< allocation failed */
  REFSPH_EIO = 3,     /*!< file input/output failed */
  REFSPH_ETHREAD = 4, /*!< a thread could not be created */
  REFSPH_ENOCONV = 5, /*!< the smoothing-length solve did not converge */
};

/** Interaction modes (how-it-works.md §8). */
enum refsph_mode {
  REFSPH_MODE_SYMMETRIC = 0,     /*!< pair tasks update both cells (Newton's 3rd law) */
  REFSPH_MODE_DETERMINISTIC = 1, /*!< each cell writes only its own particles; bitwise reproducible */
};

/** Kernels (equations.md §1). */
enum refsph_kernel {
  REFSPH_KERNEL_CUBIC_SPLINE = 0,
  REFSPH_KERNEL_WENDLAND_C2 = 1,
};

/** Integrators (docs/timebins.md). */
enum refsph_integrator {
  REFSPH_INTEGRATOR_GLOBAL = 0, /*!< one global KDK step, the smallest in the box */
  REFSPH_INTEGRATOR_BINS = 1,   /*!< individual power-of-two steps on an integer time line */
};

/** Number of time bins counted in refsph_step_stats.bin_count (bins 0 .. 56). */
#define REFSPH_NUM_BINS 57

/** Most threads an engine runs: the length of refsph_step_stats.busy. */
#define REFSPH_MAX_THREADS 64
/** Length of refsph_step_stats.ntasks_by_type: room for every task type. */
#define REFSPH_MAX_TASK_TYPES 16

/**
 * Run parameters; fill with refsph_params_default() then override. The defaults are
 * held in one place, the table behind refsph_params_default() (engine_fields.c), and
 * equal jaxsph.oracle.state.Params' (tests/test_defaults.py).
 */
struct refsph_params {
  int dim;                  /*!< 1, 2 or 3 */
  double box[3];            /*!< periodic box sides; unused axes still > 0 */
  int kernel;               /*!< enum refsph_kernel */
  double eta;               /*!< resolution eta */
  double h_tolerance;       /*!< relative Newton stop of the h solve */
  int max_h_iterations;     /*!< most density re-summations of the h solve */
  double h_min;             /*!< smallest smoothing length */
  double h_max;             /*!< largest smoothing length (may be +inf) */
  double gamma;             /*!< adiabatic index */
  double alpha;             /*!< viscosity alpha */
  double cfl;               /*!< CFL number of the time step */
  double max_volume_change; /*!< largest volume ratio over one step */
  double dt_max;            /*!< largest time step (may be +inf) */
  int threads;              /*!< worker threads incl. the caller, 1 .. REFSPH_MAX_THREADS */
  int mode;                 /*!< enum refsph_mode */
  int chaos;                /*!< nonzero: random ready-task choice and stealing (testing) */
  uint64_t chaos_seed;      /*!< seed of the chaos random streams */
  int max_parts_per_cell;   /*!< leaf size of the cell trees */
  int task_dump;            /*!< nonzero: record every task's start/end/thread */
  int integrator;           /*!< enum refsph_integrator */
  int limiter;              /*!< bins: nonzero turns the time-step limiter (wake-ups) on */
  double dt_min;            /*!< bins: smallest allowed time step (>= 0, <= dt_max) */
};

/** Opaque engine. */
struct refsph_engine;

/** One record of the task dump. */
struct refsph_task_record {
  int type;        /*!< task type index; name from refsph_task_type_name() */
  int subtype;     /*!< 0 none, 1 density, 2 force */
  int thread;      /*!< thread that ran it */
  int ci, cj;      /*!< cell indices (cj = -1 for a single-cell task) */
  int task_id;     /*!< index of the task in the graph */
  double tic, toc; /*!< start and end, seconds since the step began */
};

/** Per-step timings and counters (how-it-works.md §10). */
struct refsph_step_stats {
  double wall;           /*!< whole step, s */
  double tasked;         /*!< wall time inside the task phases, s */
  double untasked;       /*!< wall time in threadpool/serial phases, s */
  double sched_overhead; /*!< summed time threads spent obtaining tasks, s */
  double busy[REFSPH_MAX_THREADS]; /*!< per-thread time running tasks, s (first `threads`) */
  int threads;           /*!< number of threads */
  int ntasks;            /*!< tasks run in the step */
  int ntasks_by_type[REFSPH_MAX_TASK_TYPES]; /*!< tasks run, per type */
  int rebuilt;           /*!< nonzero if the cells and graph were rebuilt */
  int h_iterations;      /*!< density re-summations of the h solve (max over cells) */
  int64_t nactive;       /*!< particles updated in the step (bins: the active set; global: N) */
  int64_t nwoken;        /*!< bins: particles the limiter woke (0 in global mode) */
  int bin_min;           /*!< bins: max_active_bin(n - n_prev), the smallest active bin (global: 0) */
  int bin_max;           /*!< bins: max_active_bin(n), the largest active bin (global: 0) */
  int64_t bin_count[REFSPH_NUM_BINS]; /*!< particles per time bin after the step */
};

/** @brief Fill @p p with the spec's defaults (3D unit box, 1 thread, symmetric; equations.md §0). */
void refsph_params_default(struct refsph_params *p);

/**
 * @brief Create an engine from particle arrays (copied) and parameters.
 * @param p parameters (validated: names the bad one on error)
 * @param n number of particles (>= 1)
 * @param id unique ids, x,v (n*3, row-major), m,h,u (n); validated per particle
 * @param out receives the engine, or NULL on failure
 * @param errbuf,errlen receive the message on failure (may be NULL/0)
 * @return REFSPH_OK or an error code
 *
 * The engine is created *uninitialised*: derived fields are 0 until
 * refsph_engine_initialise() (density + ghost + force at t, equations.md §5).
 */
int refsph_engine_create(const struct refsph_params *p, size_t n, const int64_t *id,
                         const double *x, const double *v, const double *m,
                         const double *h, const double *u, struct refsph_engine **out,
                         char *errbuf, size_t errlen);

/** @brief Free an engine; accepts NULL. */
void refsph_engine_destroy(struct refsph_engine *e);

/** @brief Last error message of @p e ("" if none). */
const char *refsph_errmsg(const struct refsph_engine *e);

/**
 * @brief Density + ghost + prepare force + force at the current time. With bins: the
 * start-up at tick 0 (every particle in bin 0, then the first bins and kick1); needs a
 * time line (refsph_engine_set_timeline).
 */
int refsph_engine_initialise(struct refsph_engine *e);

/**
 * @brief One KDK step (equations.md §5). With bins: one step at the next tick
 * (refsph_engine_next_tick): drift, density, force, kick2, time step of the active set.
 * @param dt the step; <= 0 means take the CFL step the state asks for (refsph_engine_dt);
 * with bins dt must be <= 0 (a fixed dt needs integrator = global)
 */
int refsph_engine_step(struct refsph_engine *e, double dt);

/**
 * @brief Set the integer time line (bins): tick n is time
 * time_begin + n * (time_end - time_begin) / 2^57; the current time becomes tick's.
 * @param time_begin,time_end finite, time_end > time_begin
 * @param tick current tick, 0 .. 2^57
 */
int refsph_engine_set_timeline(struct refsph_engine *e, double time_begin, double time_end,
                               int64_t tick);
/** @brief The time line's begin and end (NaN, NaN before refsph_engine_set_timeline). */
int refsph_engine_timeline(const struct refsph_engine *e, double *time_begin,
                           double *time_end);
/** @brief Current tick (0 before a time line is set; -1 for a NULL engine). */
int64_t refsph_engine_tick(const struct refsph_engine *e);
/**
 * @brief The next step's tick: the smallest end of the particles' current steps
 * (equals the current tick before start-up, when every bin is 0; -1 for NULL).
 */
int64_t refsph_engine_next_tick(const struct refsph_engine *e);
/**
 * @brief Bins phase 1, and the drift to an output time: drift every particle from the
 * current tick to @p tick (>= current, <= 2^57), which becomes the current tick.
 */
int refsph_engine_drift_to(struct refsph_engine *e, int64_t tick);

/**
 * @brief Time step the current state asks for (equations.md §5.6, without t_end); with
 * bins the time to the next tick.
 */
double refsph_engine_dt(const struct refsph_engine *e);
/** @brief Current time. */
double refsph_engine_time(const struct refsph_engine *e);
/** @brief Set the current time. */
void refsph_engine_set_time(struct refsph_engine *e, double t);
/** @brief Set the time step the state asks for (e.g. a lockstep state's dt). */
void refsph_engine_set_dt(struct refsph_engine *e, double dt);
/** @brief Number of particles. */
size_t refsph_engine_count(const struct refsph_engine *e);

/**
 * @brief Copy a field out, in the engine's *input* order (by creation index).
 * @param name a field name of the list above ("id" is returned as doubles)
 * @param out n or n*3 doubles
 */
int refsph_engine_get_field(const struct refsph_engine *e, const char *name, double *out);

/**
 * @brief Overwrite a field (input order); values are validated like at creation.
 * Used by lockstep checks to give the engine the oracle's state. Setting x or h
 * may trigger a rebuild at the next step.
 */
int refsph_engine_set_field(struct refsph_engine *e, const char *name, const double *in);

/** @brief Number of components of field @p name (1 or 3), 0 if unknown. */
int refsph_field_components(const char *name);

/** @brief Statistics of the last step. */
int refsph_engine_stats(const struct refsph_engine *e, struct refsph_step_stats *out);

/** @brief Number of task records of the last step (task_dump on). */
size_t refsph_engine_task_dump_count(const struct refsph_engine *e);
/** @brief Copy the task records of the last step into @p out (count entries). */
int refsph_engine_task_dump(const struct refsph_engine *e, struct refsph_task_record *out,
                            size_t count);
/** @brief Printable name of task type @p type (NULL if out of range). */
const char *refsph_task_type_name(int type);
/** @brief Number of task types (at most REFSPH_MAX_TASK_TYPES). */
int refsph_task_type_count(void);
/** @brief Printable name of task subtype @p subtype ("none", "density", "force", "limiter"; NULL if out of range). */
const char *refsph_task_subtype_name(int subtype);
/** @brief Number of task subtypes. */
int refsph_task_subtype_count(void);

/*
 * Tables for bindings that mirror this header (jaxsph/engine_c.py): what the library
 * was compiled with, so that a binding reads it instead of copying it.
 */

/** @brief Name of status code @p code without the prefix ("OK", "EINVAL", ...; NULL if unknown). */
const char *refsph_status_name(int code);
/** @brief Number of status codes (they are 0 .. count - 1). */
int refsph_status_count(void);
/** @brief REFSPH_MAX_THREADS, the length of refsph_step_stats.busy. */
int refsph_max_threads(void);
/** @brief REFSPH_MAX_TASK_TYPES, the length of refsph_step_stats.ntasks_by_type. */
int refsph_max_task_types(void);
/** @brief Support ratio gamma_K = H/h of @p kernel in @p dim dimensions (0 if unknown). */
double refsph_kernel_gamma(int kernel, int dim);
/**
 * @brief Build id: SHA-256 (64 hex digits) of the sources the library was built from
 * (reference_c/cmake/refsph_id.cmake); jaxsph/engine_c.py refuses a mismatching library.
 */
const char *refsph_build_id(void);

/**
 * @brief sizeof a public struct: "refsph_params", "refsph_step_stats" or
 * "refsph_task_record" (0 for another name).
 */
size_t refsph_struct_size(const char *struct_name);

/**
 * @brief Field @p index of public struct @p struct_name, in declaration order.
 * @param field receives the field name
 * @param offset,size receive offsetof and sizeof of the field (a whole array for arrays)
 * @return REFSPH_OK, or REFSPH_EINVAL for an unknown struct or an index past the last field
 */
int refsph_struct_field(const char *struct_name, size_t index, const char **field,
                        size_t *offset, size_t *size);

/**
 * @brief Dependency and conflict lists of the current task graph (for tests).
 * @param deps_out receives pairs (a, b): task b waits for task a; may be NULL to count
 * @param ndeps in: capacity in pairs; out: number of pairs
 */
int refsph_engine_task_graph(const struct refsph_engine *e, int *deps_out, size_t *ndeps);

/**
 * @brief Phase-by-phase entry points for localising a disagreement (crosscheck).
 * Each runs one phase on the current state, as inside refsph_engine_step.
 */
int refsph_engine_kick1(struct refsph_engine *e, double dt);      /*!< first half kick (dt/2 applied) */
int refsph_engine_drift(struct refsph_engine *e, double dt);      /*!< drift + predict */
int refsph_engine_density(struct refsph_engine *e);                /*!< density + ghost + prepare (bins: active) */
int refsph_engine_force(struct refsph_engine *e);                  /*!< force + end force (bins: active) */
int refsph_engine_kick2(struct refsph_engine *e, double dt);      /*!< second half kick + P, c, v_sig; t += dt (bins: active, dt ignored) */
int refsph_engine_timestep(struct refsph_engine *e);               /*!< recompute dt (bins: new bins, limiter, kick1) */

#ifdef __cplusplus
}
#endif
#endif /* REFSPH_H */
