/**
 * @file main.c
 * @brief The `refsph` program: read SWIFT initial conditions, run the C engine to
 * a final time, write SWIFT-compatible snapshots (conventions.md "Interfaces").
 *
 *     refsph --ics FILE (--t-end T | --steps K) [--threads T] [--mode M] [--out DIR]
 *            [--snapshots K] [--dt DT] [--set NAME=VALUE ...] [--log FILE] [--overwrite]
 *            [--output-precision float32|float64] [--quiet]
 *     refsph --list-fields | --help
 *
 * Exit codes: 0 success; 1 the run failed (a check during the run, e.g. an h solve
 * that does not converge, or a snapshot that cannot be written); 2 bad input or
 * usage, with a one-line message on stderr. The program is this file (the run: its
 * steps, snapshots and manifest), refsph_options.c (the command line, --help,
 * --set, --list-fields) and refsph_ics.c (reading the initial conditions in a child
 * process); they are the only files of the engine that print or exit.
 */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L
#endif

#include <errno.h>
#include <hdf5.h>
#include <inttypes.h>
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "io.h"
#include "outdir.h"
#include "refsph.h"
#include "refsph_ics.h"
#include "refsph_options.h"
#include "timeline.h"

/** Exit codes (conventions.md "Interfaces"). */
enum { EXIT_OK = 0, EXIT_FAILED = 1, EXIT_USAGE = 2 };

/** First line of a `--log` file: the columns of SWIFT's timesteps.txt we keep. */
#define LOG_HEADER "# step time dt bin_min bin_max updates wakeups"

/** @brief Seconds on a monotonic clock. */
static double now(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/** What a run writes snapshots from. */
struct run {
  struct refsph_engine *e;    /*!< the engine */
  const struct io_ics *ics;   /*!< the initial conditions (ids, units) */
  struct refsph_params params; /*!< the parameters the engine was created with */
  const struct options *opt;  /*!< the command line */
  double *buf[IO_FIELD_COUNT]; /*!< one array per field, filled from the engine */
  double series_begin;        /*!< the output series: output j of K >= 2 is due at ... */
  double series_end;          /*!< ... begin + j (end - begin)/(K - 1) (with --t-end) */
  long first_index;           /*!< number of the first snapshot (a restart: its place) */
  FILE *log;                  /*!< --log (NULL: none) */
  struct io_param ps[NPARAM_DEFS + 12]; /*!< `/Parameters` entries */
  size_t nps;                 /*!< their number */
  int written;                /*!< snapshots written so far */
  double io_time;             /*!< seconds spent writing snapshots */
  long n_steps;               /*!< steps taken (set at the end) */
  struct outdir *od;          /*!< the output directory (NULL: no snapshots) */
  const char *command;        /*!< the command line, for the manifest */
  char started[32];           /*!< UTC start time, for the manifest */
};

/** @brief The current UTC time as ISO 8601 into @p buf (32 chars). */
static void utc_now(char *buf) {
  time_t t = time(NULL);
  struct tm tm;
  if (gmtime_r(&t, &tm) == NULL || strftime(buf, 32, "%Y-%m-%dT%H:%M:%S+00:00", &tm) == 0)
    snprintf(buf, 32, "unknown");
}

/**
 * @brief Write <out>/manifest.hdf5 (atomically): the run's command, engine, version,
 * status, time range and options as root attributes, the parameters as attributes of
 * `/Parameters` (jaxsph/simulate.py OutputDir.write_manifest writes the same names).
 * @return 0, or -1 with @p msg set
 */
static int write_manifest(const struct run *r, const char *status, char *msg) {
  if (r->od == NULL) return 0;
  char tmp[4200];
  snprintf(tmp, sizeof tmp, "%s.tmp", r->od->manifest);
  hid_t f = H5Fcreate(tmp, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (f < 0) return snprintf(msg, MSG_LEN, "cannot create %.900s", tmp), -1;
  const struct options *o = r->opt;
  char version[128];
  snprintf(version, sizeof version, "refsph build %s", refsph_build_id());
  const double t0 = r->ics->has_time ? r->ics->time : 0.0;
  const long long snaps = o->snapshots, threads = r->params.threads, files = r->written;
  int bad = outdir_attr_text(f, "Command", r->command) || outdir_attr_text(f, "Engine", "refsph") ||
            outdir_attr_text(f, "Version", version) || outdir_attr_text(f, "Status", status) ||
            outdir_attr_text(f, "Started", r->started) ||
            outdir_attr_num(f, "TimeStart", H5T_NATIVE_DOUBLE, &t0, 1) ||
            outdir_attr_num(f, "Snapshots", H5T_NATIVE_LLONG, &snaps, 1) ||
            outdir_attr_num(f, "NumFiles", H5T_NATIVE_LLONG, &files, 1) ||
            outdir_attr_num(f, "Threads", H5T_NATIVE_LLONG, &threads, 1) ||
            outdir_attr_text(f, "Mode", mode_names[r->params.mode == 1]);
  if (!bad && o->has_t_end) bad = outdir_attr_num(f, "TimeEnd", H5T_NATIVE_DOUBLE, &o->t_end, 1);
  if (!bad && o->steps > 0) {
    const long long k = o->steps;
    bad = outdir_attr_num(f, "Steps", H5T_NATIVE_LLONG, &k, 1);
  }
  if (!bad && o->dt > 0) bad = outdir_attr_num(f, "FixedTimeStep", H5T_NATIVE_DOUBLE, &o->dt, 1);
  if (!bad && strcmp(status, "complete") == 0) {
    const double tf = refsph_engine_time(r->e);
    const long long k = r->n_steps;
    char fin[32];
    utc_now(fin);
    bad = outdir_attr_num(f, "TimeFinal", H5T_NATIVE_DOUBLE, &tf, 1) ||
          outdir_attr_num(f, "NumSteps", H5T_NATIVE_LLONG, &k, 1) || outdir_attr_text(f, "Finished", fin);
  }
  hid_t g = bad ? H5I_INVALID_HID : H5Gcreate2(f, "Parameters", H5P_DEFAULT, H5P_DEFAULT,
                                               H5P_DEFAULT);
  if (g < 0) bad = 1;
  for (size_t k = 0; !bad && k < r->nps; k++) {
    const struct io_param *q = &r->ps[k];
    bad = q->type == IO_PARAM_STRING ? outdir_attr_text(g, q->name, q->text)
          : q->type == IO_PARAM_DOUBLE
              ? outdir_attr_num(g, q->name, H5T_NATIVE_DOUBLE, q->d, (hsize_t)q->count)
              : outdir_attr_num(g, q->name, H5T_NATIVE_INT64, q->i, (hsize_t)q->count);
  }
  if (g >= 0) H5Gclose(g);
  if (H5Fclose(f) < 0) bad = 1;
  if (bad || rename(tmp, r->od->manifest) != 0) {
    unlink(tmp);
    return snprintf(msg, MSG_LEN, "cannot write the manifest %.900s", r->od->manifest), -1;
  }
  return 0;
}

/** @brief Fill the `/Parameters` entries: every parameter plus the run's options. */
static void run_parameters(struct run *r) {
  const struct refsph_params *p = &r->params;
  size_t n = 0;
  r->ps[n++] = (struct io_param){.name = "dim", .type = IO_PARAM_INT, .count = 1, .i = {p->dim}};
  r->ps[n++] = (struct io_param){.name = "box", .type = IO_PARAM_DOUBLE, .count = 3,
                                 .d = {p->box[0], p->box[1], p->box[2]}};
  for (size_t k = 0; k < NPARAM_DEFS; k++) {
    const struct param_def *d = &param_defs[k];
    const char *field = (const char *)p + d->offset;
    struct io_param q = {.name = d->name, .count = 1};
    int iv;
    uint64_t uv;
    switch (d->kind) {
      case PK_DOUBLE:
        q.type = IO_PARAM_DOUBLE;
        memcpy(&q.d[0], field, sizeof(double));
        break;
      case PK_INT:
        q.type = IO_PARAM_INT;
        memcpy(&iv, field, sizeof iv);
        q.i[0] = iv;
        break;
      case PK_U64:
        q.type = IO_PARAM_INT; /* stored as int64: a seed keeps its bits */
        memcpy(&uv, field, sizeof uv);
        q.i[0] = (int64_t)uv;
        break;
      default:
        memcpy(&iv, field, sizeof iv);
        q.type = IO_PARAM_STRING;
        q.text = d->kind == PK_KERNEL   ? (iv == 1 ? kernel_names[1] : kernel_names[0])
                 : d->kind == PK_MODE ? (iv == 1 ? mode_names[1] : mode_names[0])
                                      : (iv == 1 ? integrator_names[1] : integrator_names[0]);
    }
    r->ps[n++] = q;
  }
  r->ps[n++] = (struct io_param){.name = "engine", .type = IO_PARAM_STRING, .text = "c"};
  r->ps[n++] = (struct io_param){.name = "ics", .type = IO_PARAM_STRING, .text = r->opt->ics};
  if (r->opt->has_t_end)
    r->ps[n++] = (struct io_param){.name = "t_end", .type = IO_PARAM_DOUBLE, .count = 1,
                                   .d = {r->opt->t_end}};
  if (r->opt->steps > 0)
    r->ps[n++] = (struct io_param){.name = "steps", .type = IO_PARAM_INT, .count = 1,
                                   .i = {r->opt->steps}};
  if (r->opt->dt > 0)
    r->ps[n++] = (struct io_param){.name = "fixed_dt", .type = IO_PARAM_DOUBLE, .count = 1,
                                   .d = {r->opt->dt}};
  r->ps[n++] = (struct io_param){.name = "snapshots", .type = IO_PARAM_INT, .count = 1,
                                 .i = {r->opt->snapshots}};
  r->nps = n;
}

/**
 * @brief The velocities a time-bin snapshot at tick @p n_o holds (timebins.md §7):
 * v_full + a (n_o - c) tau with c the middle tick of each particle's step at n_o,
 * computed as jaxsph.oracle.timeline.output_velocity does ((n_o - c) tau first);
 * the predicted v for a particle without a step yet (bin 0).
 */
static void output_velocities(size_t n, const double *v, const double *v_full,
                              const double *a, const double *bins, int64_t n_o, double tau,
                              double *out) {
  for (size_t i = 0; i < n; i++) {
    const int b = (int)bins[i];
    double dt = 0.0;
    if (b > 0) {
      const int64_t c = (step_begin(n_o, b) + step_end(n_o, b)) / 2; /* both multiples of 4 */
      dt = (double)(n_o - c) * tau;
    }
    for (int k = 0; k < 3; k++)
      out[3 * i + k] = b > 0 ? v_full[3 * i + k] + a[3 * i + k] * dt : v[3 * i + k];
  }
}

/**
 * @brief Write the engine's current state as snapshot r->first_index + r->written.
 *
 * Afterwards the engine's cells are rebuilt at the next step (refsph_engine_set_field
 * of the positions it holds), as they are in a run restarted from this file, so that
 * the restart sums in the same order and ends bit for bit where this run ends
 * (formats.md §2 "Restart files").
 */
static int write_snapshot(struct run *r, char *msg) {
  const double t0 = now();
  size_t nt;
  const struct io_field *t = io_field_table(&nt);
  struct io_snapshot s;
  memset(&s, 0, sizeof s);
  s.n = r->ics->n;
  s.time = refsph_engine_time(r->e);
  s.dt = refsph_engine_dt(r->e);
  s.params = r->params;
  s.units = r->ics->units;
  s.id = r->ics->id;
  s.parameters = r->ps;
  s.nparameters = r->nps;
  s.precision = r->opt->output_precision;
  const int bins = r->params.integrator == REFSPH_INTEGRATOR_BINS;
  s.integrator = integrator_names[bins];
  s.tick = refsph_engine_tick(r->e);
  refsph_engine_timeline(r->e, &s.time_begin, &s.time_end);
  for (size_t k = 0; k < nt; k++) {
    if (k == IO_FIELD_ID || k == IO_FIELD_ENTROPY || k == IO_FIELD_V_SNAPSHOT) continue;
    if (refsph_engine_get_field(r->e, t[k].field, r->buf[k]) != REFSPH_OK)
      return snprintf(msg, MSG_LEN, "cannot read field %s from the engine: %s", t[k].field,
                      refsph_errmsg(r->e)),
             -1;
    s.field[k] = r->buf[k];
  }
  if (bins) {
    const double tau = (s.time_end - s.time_begin) / (double)TIMELINE_MAX_TICKS;
    output_velocities(s.n, r->buf[IO_FIELD_V], r->buf[IO_FIELD_V_FULL],
                      r->buf[IO_FIELD_A_HYDRO], r->buf[IO_FIELD_TIME_BIN], s.tick, tau,
                      r->buf[IO_FIELD_V_SNAPSHOT]);
    s.field[IO_FIELD_V_SNAPSHOT] = r->buf[IO_FIELD_V_SNAPSHOT];
  }
  char path[4096], err[MSG_LEN];
  snprintf(path, sizeof path, "%s/snapshot_%04ld.hdf5", r->opt->out,
           r->first_index + r->written);
  if (io_write_snapshot(path, &s, err, sizeof err) != REFSPH_OK)
    return snprintf(msg, MSG_LEN, "%s", err), -1;
  if (!r->opt->quiet) printf("snapshot %s at t = %.9g\n", path, s.time);
  r->written++;
  if (refsph_engine_set_field(r->e, "x", r->buf[IO_FIELD_X]) != REFSPH_OK)
    return snprintf(msg, MSG_LEN, "after writing %.900s: %s", path, refsph_errmsg(r->e)), -1;
  r->io_time += now() - t0;
  return 0;
}

/** @brief Exit code for an engine status before the run (bad input) or during it. */
static int exit_code(int status, int before_run) {
  if (status == REFSPH_OK) return EXIT_OK;
  if (before_run && (status == REFSPH_EINVAL || status == REFSPH_EIO)) return EXIT_USAGE;
  return EXIT_FAILED;
}

/** @brief Time of output @p j of the series of a run to --t-end with K >= 2 outputs. */
static double output_time(const struct run *r, long j) {
  return r->series_begin +
         (double)j * (r->series_end - r->series_begin) / (double)(r->opt->snapshots - 1);
}

/**
 * @brief Tick of output @p j of a time-bin run: trunc((t_j - begin)/tau) (timebins.md
 * §7); the last output (and the only one with K = 1) is the end of the time line.
 */
static int64_t output_tick(const struct run *r, long j, double begin, double tau) {
  if (j >= r->opt->snapshots - 1) return TIMELINE_MAX_TICKS;
  return (int64_t)((output_time(r, j) - begin) / tau);
}

/** Totals over the steps of a run, for the closing line. */
struct run_totals {
  double wall, tasked, untasked; /*!< seconds */
  long long updates;             /*!< particle updates (active particles summed) */
};

/**
 * @brief After step @p step: add its statistics to @p tot, print the progress line and
 * write the --log line (flushed, so that a killed run keeps what it logged).
 * @param dt the step's length in time
 * @param bin_min the smallest active bin (bins: maxbin of the ticks since the last step),
 *        or -1 for the engine's statistics
 * @return 0, or -1 with @p msg set (the log cannot be written)
 */
static int after_step(struct run *r, long step, double dt, int bin_min, struct run_totals *tot,
                      char *msg) {
  struct refsph_step_stats st;
  if (refsph_engine_stats(r->e, &st) != REFSPH_OK) return 0;
  if (bin_min >= 0) st.bin_min = bin_min;
  tot->wall += st.wall;
  tot->tasked += st.tasked;
  tot->untasked += st.untasked;
  tot->updates += st.nactive;
  if (!r->opt->quiet)
    printf("step %6ld  t = %.9e  dt = %.3e  active = %lld  bins %d..%d  wall = %.3f ms  "
           "tasks = %d%s\n",
           step, refsph_engine_time(r->e), dt, (long long)st.nactive, st.bin_min, st.bin_max,
           1e3 * st.wall, st.ntasks, st.rebuilt ? "  (rebuilt)" : "");
  if (r->log != NULL &&
      (fprintf(r->log, "%ld %.17g %.17g %d %d %lld %lld\n", step, refsph_engine_time(r->e), dt,
               st.bin_min, st.bin_max, (long long)st.nactive, (long long)st.nwoken) < 0 ||
       fflush(r->log) != 0))
    return snprintf(msg, MSG_LEN, "cannot write the log %.900s: %s", r->opt->log,
                    strerror(errno)),
           -1;
  return 0;
}

/**
 * @brief Global steps to the end, writing the snapshots on the way.
 *
 * With K = --snapshots >= 2, outputs 0 .. K-2 are intermediate: output j is due at
 * output_time(j) (the step is clamped to land on it), or without --t-end after step
 * round(j steps/(K-1)); output K-1 is the final state, also when --steps ends a run to
 * --t-end early. K = 1 writes the final state only. A restart skips the outputs of its
 * series before its start (the first run wrote them).
 *
 * @return an exit code, with @p msg set on failure
 */
static int run_global(struct run *r, struct run_totals *tot, long *nsteps, char *msg) {
  const struct options *o = r->opt;
  const double t_start = refsph_engine_time(r->e);
  const long n_mid = o->snapshots >= 2 ? o->snapshots - 1 : 0;
  long next = 0; /* next intermediate output */
  while (o->has_t_end && next < n_mid && output_time(r, next) < t_start) next++;
  r->first_index = next;
  long step = 0;
  for (;;) {
    const double t = refsph_engine_time(r->e);
    while (next < n_mid && (o->has_t_end ? t >= output_time(r, next)
                                         : 2 * step * n_mid >= 2 * next * o->steps - n_mid)) {
      if (write_snapshot(r, msg)) return EXIT_FAILED;
      next++;
    }
    if ((o->has_t_end && t >= o->t_end) || (o->steps > 0 && step >= o->steps)) break;

    /* The step: CFL (or fixed), clamped to the next output time and to t_end. */
    double dt = o->dt > 0 ? o->dt : refsph_engine_dt(r->e);
    double target = INFINITY;
    if (o->has_t_end) target = next < n_mid ? output_time(r, next) : o->t_end;
    const int clamped = t + dt >= target;
    if (clamped) dt = target - t;
    if (!(dt > 0) || !isfinite(dt))
      return snprintf(msg, MSG_LEN, "time step is %g at t = %.17g (step %ld): cannot go on", dt,
                      t, step + 1),
             EXIT_FAILED;
    int status = refsph_engine_step(r->e, dt);
    if (status != REFSPH_OK)
      return snprintf(msg, MSG_LEN, "step %ld at t = %.17g: %s", step + 1, t,
                      refsph_errmsg(r->e)),
             EXIT_FAILED;
    /* Land exactly on the target, not one rounding short of it. */
    if (clamped) refsph_engine_set_time(r->e, target);
    step++;
    if (after_step(r, step, dt, -1, tot, msg)) return EXIT_FAILED;
  }
  *nsteps = step;
  return EXIT_OK;
}

/**
 * @brief The tick of the last step of a time-bin state: the current tick, or for a
 * restart (whose tick may be an output's, between steps) the last tick at which a
 * particle began its current step, max_i D_i floor(n / D_i), D_i = bin_step(b_i): the
 * step log's dt and bin_min then continue as in the first run (timebins.md §7).
 */
static int64_t last_step_tick(const struct run *r) {
  const int64_t n = refsph_engine_tick(r->e);
  if (!r->ics->restart) return n;
  int64_t last = -1;
  for (size_t i = 0; i < r->ics->n; i++) {
    const int b = (int)r->ics->field[IO_FIELD_TIME_BIN][i];
    if (b > 0 && bin_step(b) * (n / bin_step(b)) > last) last = bin_step(b) * (n / bin_step(b));
  }
  return last >= 0 ? last : n;
}

/**
 * @brief Time-bin steps to the end of the time line (or --steps), writing the snapshots
 * of timebins.md §7: output j at tick n_o = trunc((t_j - begin)/tau) is written after
 * the step at tick n whose next tick n' > n_o, by drifting every particle to n_o (a
 * real drift: the next step drifts on from n_o). A restart at tick n skips the outputs
 * before n (the first run wrote them).
 *
 * @return an exit code, with @p msg set on failure
 */
static int run_bins(struct run *r, struct run_totals *tot, long *nsteps, char *msg) {
  const struct options *o = r->opt;
  double begin, end;
  refsph_engine_timeline(r->e, &begin, &end);
  const double tau = (end - begin) / (double)TIMELINE_MAX_TICKS;
  const long k_out = o->snapshots;
  long next = 0;
  while (next < k_out && output_tick(r, next, begin, tau) < refsph_engine_tick(r->e)) next++;
  r->first_index = next;
  int64_t written_at = -1; /* tick of the last snapshot */
  int64_t n_step = last_step_tick(r); /* the last step's tick (an output drift is none) */
  long step = 0;
  for (;;) {
    const int64_t n_next = refsph_engine_next_tick(r->e);
    for (int64_t n_o; next < k_out && (n_o = output_tick(r, next, begin, tau)) < n_next; next++) {
      if (n_o != refsph_engine_tick(r->e) && refsph_engine_drift_to(r->e, n_o) != REFSPH_OK)
        return snprintf(msg, MSG_LEN, "drift to the output at t = %.17g: %s",
                        begin + (double)n_o * tau, refsph_errmsg(r->e)),
               EXIT_FAILED;
      if (write_snapshot(r, msg)) return EXIT_FAILED;
      written_at = n_o;
    }
    const int64_t n = refsph_engine_tick(r->e);
    if (n >= TIMELINE_MAX_TICKS) break; /* the end's output was due above */
    if (o->steps > 0 && step >= o->steps) {
      if (k_out > 0 && written_at != n && write_snapshot(r, msg)) return EXIT_FAILED;
      break;
    }
    const double t = refsph_engine_time(r->e);
    int status = refsph_engine_step(r->e, 0.0);
    if (status != REFSPH_OK)
      return snprintf(msg, MSG_LEN, "step %ld at t = %.17g: %s", step + 1, t,
                      refsph_errmsg(r->e)),
             EXIT_FAILED;
    step++;
    const int64_t n_new = refsph_engine_tick(r->e);
    if (after_step(r, step, (double)(n_new - n_step) * tau, max_active_bin(n_new - n_step), tot,
                   msg))
      return EXIT_FAILED;
    n_step = n_new;
  }
  *nsteps = step;
  return EXIT_OK;
}

/** @brief Step the engine to the end (run_global or run_bins) and finish the run. */
static int run_steps(struct run *r, char *msg) {
  const double t_start = refsph_engine_time(r->e);
  struct run_totals tot = {0, 0, 0, 0};
  long step = 0;
  const int code = r->params.integrator == REFSPH_INTEGRATOR_BINS
                       ? run_bins(r, &tot, &step, msg)
                       : run_global(r, &tot, &step, msg);
  if (code != EXIT_OK) return code;
  if (r->params.integrator != REFSPH_INTEGRATOR_BINS && r->opt->snapshots > 0 &&
      write_snapshot(r, msg))
    return EXIT_FAILED;
  r->n_steps = step;
  if (write_manifest(r, "complete", msg)) return EXIT_FAILED;
  printf("refsph: %ld steps, t = %.9g -> %.9g, %zu particles, %d thread%s (%s, %s): engine "
         "%.3f s (%.3f ms/step; tasks %.3f s, other phases %.3f s), %lld particle updates, %d "
         "snapshots in %.3f s\n",
         step, t_start, refsph_engine_time(r->e), r->ics->n, r->params.threads,
         r->params.threads == 1 ? "" : "s", mode_names[r->params.mode == 1],
         integrator_names[r->params.integrator == REFSPH_INTEGRATOR_BINS], tot.wall,
         step ? 1e3 * tot.wall / (double)step : 0.0, tot.tasked, tot.untasked, tot.updates,
         r->written, r->io_time);
  return EXIT_OK;
}

/** @brief Report @p msg on stderr and return @p code. */
static int fail(int code, const char *msg) {
  fprintf(stderr, "refsph: %s\n", msg);
  return code;
}

/**
 * @brief A restart file's integrator (formats.md §2 "Restart files"): another one given
 * with --set is bad usage. @return 0, or -1 with @p msg set
 */
static int restart_integrator(const struct options *o, const struct io_ics *ics,
                              struct refsph_params *p, char *msg) {
  if (!ics->restart) return 0;
  if (set_given(o, "integrator") && p->integrator != ics->integrator)
    return snprintf(msg, MSG_LEN, "%.700s is a restart file of a run with integrator = %s: "
                    "it continues with it (drop --set integrator)", o->ics,
                    integrator_names[ics->integrator]), -1;
  p->integrator = ics->integrator;
  return 0;
}

/**
 * @brief Settle the end time and the output series of the run (a restart file
 * continues its own, formats.md §2 "Restart files"), before anything is computed (and
 * after the parameters were checked). @return 0, or -1 with @p msg set (bad usage)
 */
static int plan_run(struct options *o, const struct io_ics *ics, const struct refsph_params *p,
                    double t_start, struct run *r, char *msg) {
  const int line = ics->restart && isfinite(ics->time_begin);
  if (line && !o->has_t_end) {
    o->has_t_end = 1;
    o->t_end = ics->time_end;
  }
  const int bins = p->integrator == REFSPH_INTEGRATOR_BINS;
  if (bins && o->dt > 0)
    return snprintf(msg, MSG_LEN, "--dt: a fixed dt needs integrator = global "
                    "(--set integrator=global)"), -1;
  if (!o->has_t_end && (bins || o->steps == 0))
    return snprintf(msg, MSG_LEN, bins ? "integrator = bins needs --t-end T: its time line "
                    "runs from the start time to T" : "one of --t-end T or --steps K is "
                    "required"), -1;
  if (o->has_t_end && !(o->t_end > t_start))
    return snprintf(msg, MSG_LEN, "--t-end %.17g is not after the start time %.17g of %.900s",
                    o->t_end, t_start, o->ics), -1;
  /* The series: a restart to the end of its time line continues the first run's. */
  const int continues = line && o->t_end == ics->time_end;
  if (ics->restart && bins && !continues)
    return snprintf(msg, MSG_LEN, "--t-end %.17g is not the end %.17g of the time line of the "
                    "restart file %.600s: a run with time bins continues on its time line",
                    o->t_end, ics->time_end, o->ics), -1;
  r->series_begin = continues ? ics->time_begin : t_start;
  r->series_end = o->t_end;
  return 0;
}

/**
 * @brief Give a new engine the whole state of a restart file instead of initialising
 * it: every field, the time line and tick, the time and the step the state asks for.
 * The positions are set again last, so that the cells are rebuilt at the first step, as
 * they are in the first run after it wrote the file (write_snapshot).
 */
static int restart_engine(struct refsph_engine *e, const struct io_ics *ics,
                          const struct run *r, double t_start) {
  const struct io_field *t = io_field_table(NULL);
  int status = REFSPH_OK;
  for (int k = 0; k < IO_FIELD_COUNT && status == REFSPH_OK; k++)
    if (io_is_restart_row(k)) status = refsph_engine_set_field(e, t[k].field, ics->field[k]);
  if (status == REFSPH_OK && isfinite(ics->time_begin) &&
      r->series_begin == ics->time_begin)
    status = refsph_engine_set_timeline(e, ics->time_begin, ics->time_end, ics->tick);
  else if (status == REFSPH_OK && r->opt->has_t_end)
    status = refsph_engine_set_timeline(e, t_start, r->opt->t_end, 0);
  if (status != REFSPH_OK) return status;
  if (r->params.integrator != REFSPH_INTEGRATOR_BINS) refsph_engine_set_time(e, t_start);
  refsph_engine_set_dt(e, ics->dt);
  return refsph_engine_set_field(e, "x", ics->x);
}

int main(int argc, char **argv) {
  struct options opt;
  char msg[MSG_LEN] = "";
  if (parse_options(argc, argv, &opt, msg)) return fail(EXIT_USAGE, msg);
  if (opt.help) {
    usage(stdout);
    return EXIT_OK;
  }

  struct refsph_params params;
  refsph_params_default(&params);
  for (int k = 0; k < opt.nsets; k++)
    if (apply_set(&params, opt.sets[k], msg)) return fail(EXIT_USAGE, msg);
  if (opt.list_fields) {
    list_fields(params.gamma);
    return EXIT_OK;
  }
  if (opt.threads > 0) params.threads = opt.threads;
  if (opt.mode >= 0) params.mode = opt.mode;

  const double t_read = now();
  struct io_ics ics;
  int status = read_ics_guarded(opt.ics, &ics, msg, sizeof msg);
  if (status != REFSPH_OK) return fail(status == REFSPH_ENOMEM ? EXIT_FAILED : EXIT_USAGE, msg);
  params.dim = ics.dim;
  memcpy(params.box, ics.box, sizeof params.box);
  const double t_start = ics.has_time ? ics.time : 0.0;
  int code = EXIT_OK;
  FILE *log = NULL;
  struct run r;
  struct outdir od;
  memset(&r, 0, sizeof r);
  memset(&od, 0, sizeof od);
  r.ics = &ics;
  r.opt = &opt;
  r.params = params;
  utc_now(r.started);
  size_t cmd_len = sizeof "refsph";
  for (int k = 0; k < argc; k++) cmd_len += strlen(argv[k]) + 1;
  char *command = malloc(cmd_len);
  if (command == NULL) {
    io_ics_clean(&ics);
    return fail(EXIT_FAILED, "out of memory");
  }
  command[0] = '\0';
  for (int k = 0; k < argc; k++) {
    if (k > 0) strcat(command, " ");
    strcat(command, k == 0 ? "refsph" : argv[k]);
  }
  r.command = command;
  if (restart_integrator(&opt, &ics, &params, msg)) {
    code = fail(EXIT_USAGE, msg);
    goto done;
  }
  r.params = params;
  /* The parameters are checked first (by the engine); a restart file's v is the
   * predicted velocity (PredictedVelocities). */
  status = refsph_engine_create(&params, ics.n, ics.id, ics.x,
                                ics.restart ? ics.field[IO_FIELD_V] : ics.v, ics.m, ics.h,
                                ics.u, &r.e, msg, sizeof msg);
  if (status != REFSPH_OK) {
    code = fail(exit_code(status, 1), msg);
    goto done;
  }
  if (plan_run(&opt, &ics, &params, t_start, &r, msg)) {
    code = fail(EXIT_USAGE, msg);
    goto done;
  }
  if (ics.restart)
    status = restart_engine(r.e, &ics, &r, t_start);
  else if (opt.has_t_end)
    status = refsph_engine_set_timeline(r.e, t_start, opt.t_end, 0);
  else
    refsph_engine_set_time(r.e, t_start);
  if (status != REFSPH_OK) {
    snprintf(msg, sizeof msg, "%s%.900s: %s", ics.restart ? "restarting from " : "",
             opt.ics, refsph_errmsg(r.e));
    code = fail(exit_code(status, 1), msg);
    goto done;
  }
  /* The output directory is checked (and locked) before anything is computed. */
  if (opt.snapshots > 0) {
    if (outdir_prepare(&od, opt.out, opt.overwrite, msg)) {
      code = fail(EXIT_USAGE, msg);
      goto done;
    }
    r.od = &od;
  }
  if (opt.log != NULL) {
    if ((log = fopen(opt.log, "w")) == NULL || fprintf(log, "%s\n", LOG_HEADER) < 0 ||
        fflush(log) != 0) {
      snprintf(msg, sizeof msg, "--log %.900s: cannot write it: %s", opt.log, strerror(errno));
      code = fail(EXIT_USAGE, msg);
      goto done;
    }
    r.log = log;
  }
  const double t_init = now();
  if (!ics.restart && (status = refsph_engine_initialise(r.e)) != REFSPH_OK) {
    snprintf(msg, sizeof msg, "initialising at t = %.17g: %s", t_start, refsph_errmsg(r.e));
    code = fail(exit_code(status, 1), msg);
    goto done;
  }
  if (!opt.quiet)
    printf("refsph: %s: %zu particles, %dD, box %g x %g x %g; read %.3f s, %s %.3f s\n",
           opt.ics, ics.n, ics.dim, ics.box[0], ics.box[1], ics.box[2], t_init - t_read,
           ics.restart ? "restarted (no initialisation)" : "initialised", now() - t_init);
  if (opt.snapshots > 0) {
    size_t nt;
    const struct io_field *t = io_field_table(&nt);
    for (size_t k = 0; k < nt; k++)
      if ((r.buf[k] = malloc(ics.n * (size_t)t[k].components * sizeof(double))) == NULL) {
        code = fail(EXIT_FAILED, "out of memory for the snapshot buffers");
        goto done;
      }
  }
  run_parameters(&r);
  if (write_manifest(&r, "running", msg)) {
    code = fail(EXIT_FAILED, msg);
    goto done;
  }
  if ((code = run_steps(&r, msg)) != EXIT_OK) {
    char ignored[MSG_LEN];
    fail(code, msg);
    write_manifest(&r, "failed", ignored);
  }

done:
  if (log != NULL && fclose(log) != 0 && code == EXIT_OK)
    code = fail(EXIT_FAILED, "cannot finish writing the --log file");
  outdir_release(&od);
  free(command);
  for (int k = 0; k < IO_FIELD_COUNT; k++) free(r.buf[k]);
  refsph_engine_destroy(r.e);
  io_ics_clean(&ics);
  return code;
}
