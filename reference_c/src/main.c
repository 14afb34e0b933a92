/**
 * @file main.c
 * @brief The `refsph` program: read SWIFT initial conditions, run the C engine to
 * a final time, write SWIFT-compatible snapshots (conventions.md "Interfaces").
 *
 *     refsph --ics FILE (--t-end T | --steps K) [--threads T] [--mode M] [--out DIR]
 *            [--snapshots K] [--dt DT] [--set NAME=VALUE ...] [--overwrite] [--quiet]
 *     refsph --list-fields | --help
 *
 * Exit codes: 0 success; 1 the run failed (a check during the run, e.g. an h solve
 * that does not converge, or a snapshot that cannot be written); 2 bad input or
 * usage, with a one-line message on stderr. This is the only file of the engine
 * that prints or exits.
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
#include <sys/wait.h>
#include <unistd.h>

#include "io.h"
#include "outdir.h"
#include "refsph.h"

/** Exit codes (conventions.md "Interfaces"). */
enum { EXIT_OK = 0, EXIT_FAILED = 1, EXIT_USAGE = 2 };

/** Length of message buffers. */
#define MSG_LEN OUTDIR_MSG_LEN

/** Most `--set` options on one command line. */
#define MAX_SETS 64

/** Kinds of run parameters that `--set` can change. */
enum param_kind { PK_DOUBLE, PK_INT, PK_U64, PK_KERNEL, PK_MODE };

/** A run parameter: name (as jaxsph's Params), kind and place in struct refsph_params. */
struct param_def {
  const char *name; /*!< `--set` name and `/Parameters` attribute */
  int kind;         /*!< enum param_kind */
  size_t offset;    /*!< offsetof(struct refsph_params, ...) */
};

#define PARAM(name, kind) {#name, kind, offsetof(struct refsph_params, name)}
/** Every settable parameter; dim and box come from the initial conditions. */
static const struct param_def param_defs[] = {
    PARAM(kernel, PK_KERNEL),
    PARAM(eta, PK_DOUBLE),
    PARAM(h_tolerance, PK_DOUBLE),
    PARAM(max_h_iterations, PK_INT),
    PARAM(h_min, PK_DOUBLE),
    PARAM(h_max, PK_DOUBLE),
    PARAM(gamma, PK_DOUBLE),
    PARAM(alpha, PK_DOUBLE),
    PARAM(cfl, PK_DOUBLE),
    PARAM(max_volume_change, PK_DOUBLE),
    PARAM(dt_max, PK_DOUBLE),
    PARAM(threads, PK_INT),
    PARAM(mode, PK_MODE),
    PARAM(max_parts_per_cell, PK_INT),
    PARAM(chaos, PK_INT),
    PARAM(chaos_seed, PK_U64),
};
#undef PARAM
#define NPARAM_DEFS (sizeof param_defs / sizeof param_defs[0])

/** Kernel and mode names, indexed by enum refsph_kernel and enum refsph_mode. */
static const char *const kernel_names[] = {[REFSPH_KERNEL_CUBIC_SPLINE] = "cubic_spline",
                                           [REFSPH_KERNEL_WENDLAND_C2] = "wendland_c2"};
static const char *const mode_names[] = {[REFSPH_MODE_SYMMETRIC] = "symmetric",
                                         [REFSPH_MODE_DETERMINISTIC] = "deterministic"};

/** The command line. */
struct options {
  const char *ics;            /*!< --ics */
  const char *out;            /*!< --out (default ".") */
  int has_t_end;              /*!< --t-end given */
  double t_end;               /*!< --t-end */
  long steps;                 /*!< --steps (0: no limit) */
  double dt;                  /*!< --dt (0: the CFL step) */
  long snapshots;             /*!< --snapshots (default 2) */
  int threads;                /*!< --threads (0: not given) */
  int mode;                   /*!< --mode (-1: not given) */
  const char *sets[MAX_SETS]; /*!< --set NAME=VALUE */
  int nsets;                  /*!< number of --set */
  int quiet;                  /*!< --quiet */
  int overwrite;              /*!< --overwrite */
  int list_fields;            /*!< --list-fields */
  int help;                   /*!< --help */
};

/** @brief Print the usage text to @p fp. */
static void usage(FILE *fp) {
  fprintf(fp,
          "usage: refsph --ics FILE (--t-end T | --steps K) [options]\n"
          "       refsph --list-fields | --help\n"
          "\n"
          "Run the C task engine (Minimal SPH) from SWIFT-format initial conditions and\n"
          "write SWIFT-format snapshots <out>/snapshot_NNNN.hdf5, the first at the start\n"
          "time (the ICs' /Header Time, else 0), the last at the end.\n"
          "\n"
          "  --ics FILE           initial conditions (HDF5; a snapshot restarts a run)\n"
          "  --t-end T            run until time T (the step is clamped to land on T)\n"
          "  --steps K            run at most K steps\n"
          "  --dt DT              fixed time step instead of the CFL/h-change step\n"
          "  --threads T          threads, including the main one (default 1)\n"
          "  --mode M             symmetric (default) or deterministic\n"
          "  --out DIR            output directory, created if missing (default .); a run\n"
          "                       refuses a DIR that holds another run's series (snapshots\n"
          "                       or manifest.hdf5) and a DIR another run is writing into\n"
          "                       (lock file .jaxsph.lock); writes DIR/manifest.hdf5\n"
          "  --overwrite          remove another run's series (and stale temporary files)\n"
          "                       from DIR first instead of refusing\n"
          "  --snapshots K        number of snapshots, evenly spaced in time (in steps\n"
          "                       without --t-end), first and last included (default 2;\n"
          "                       1: the end only; 0: none)\n"
          "  --set NAME=VALUE     set a run parameter (repeatable); NAME is one of\n"
          "                       ");
  for (size_t k = 0; k < NPARAM_DEFS; k++)
    fprintf(fp, "%s%s", param_defs[k].name, k + 1 < NPARAM_DEFS ? ", " : "\n");
  fprintf(fp,
          "  --quiet              no per-step progress lines\n"
          "  --list-fields        print the HDF5 table: field dataset U_M U_L U_t U_I U_T\n"
          "  --help               this text\n"
          "\n"
          "Exit codes: 0 success, 1 the run failed, 2 bad input or usage.\n");
}

/** @brief Parse a finite double filling all of @p s. */
static int parse_double(const char *s, double *out) {
  char *end;
  errno = 0;
  double v = strtod(s, &end);
  if (s[0] == '\0' || *end != '\0' || errno == ERANGE || !isfinite(v)) return -1;
  *out = v;
  return 0;
}

/** @brief Parse a decimal integer in [lo, hi] filling all of @p s. */
static int parse_long(const char *s, long lo, long hi, long *out) {
  char *end;
  errno = 0;
  long v = strtol(s, &end, 10);
  if (s[0] == '\0' || *end != '\0' || errno == ERANGE || v < lo || v > hi) return -1;
  *out = v;
  return 0;
}

/** @brief Index of @p s in @p names (n entries), or -1. */
static int lookup(const char *s, const char *const *names, int n) {
  for (int k = 0; k < n; k++)
    if (strcmp(s, names[k]) == 0) return k;
  return -1;
}

/**
 * @brief Parse the command line into @p o.
 * @return 0, or -1 with a message in @p msg
 */
static int parse_options(int argc, char **argv, struct options *o, char *msg) {
  memset(o, 0, sizeof *o);
  o->out = ".";
  o->snapshots = 2;
  o->mode = -1;
  for (int i = 1; i < argc; i++) {
    const char *arg = argv[i];
    char name[64];
    const char *val = NULL;
    const char *eq = strncmp(arg, "--", 2) == 0 ? strchr(arg, '=') : NULL;
    if (eq != NULL && (size_t)(eq - arg) < sizeof name) {
      memcpy(name, arg, (size_t)(eq - arg));
      name[eq - arg] = '\0';
      val = eq + 1;
    } else {
      snprintf(name, sizeof name, "%s", arg);
    }
    /* Flags first; every other option takes a value. */
    if (!strcmp(name, "--help") || !strcmp(name, "-h")) {
      o->help = 1;
      continue;
    }
    if (!strcmp(name, "--quiet") || !strcmp(name, "--list-fields") ||
        !strcmp(name, "--overwrite")) {
      if (val != NULL) return snprintf(msg, MSG_LEN, "%s takes no value", name), -1;
      if (!strcmp(name, "--quiet")) o->quiet = 1;
      else if (!strcmp(name, "--overwrite")) o->overwrite = 1;
      else o->list_fields = 1;
      continue;
    }
    static const char *const with_value[] = {"--ics",   "--t-end", "--steps", "--dt",
                                             "--threads", "--mode", "--out",  "--snapshots",
                                             "--set"};
    if (lookup(name, with_value, (int)(sizeof with_value / sizeof with_value[0])) < 0)
      return snprintf(msg, MSG_LEN, "unknown option %s (see refsph --help)", arg), -1;
    if (val == NULL) {
      if (i + 1 >= argc) return snprintf(msg, MSG_LEN, "%s needs a value", name), -1;
      val = argv[++i];
    }
    long lv;
    if (!strcmp(name, "--ics")) {
      o->ics = val;
    } else if (!strcmp(name, "--out")) {
      if (val[0] == '\0') return snprintf(msg, MSG_LEN, "--out is empty"), -1;
      o->out = val;
    } else if (!strcmp(name, "--t-end")) {
      if (parse_double(val, &o->t_end))
        return snprintf(msg, MSG_LEN, "--t-end is '%s', must be a finite number", val), -1;
      o->has_t_end = 1;
    } else if (!strcmp(name, "--dt")) {
      if (parse_double(val, &o->dt) || !(o->dt > 0))
        return snprintf(msg, MSG_LEN, "--dt is '%s', must be a number > 0", val), -1;
    } else if (!strcmp(name, "--steps")) {
      if (parse_long(val, 1, 1000000000L, &o->steps))
        return snprintf(msg, MSG_LEN, "--steps is '%s', must be an integer >= 1", val), -1;
    } else if (!strcmp(name, "--snapshots")) {
      if (parse_long(val, 0, 100000L, &o->snapshots))
        return snprintf(msg, MSG_LEN, "--snapshots is '%s', must be an integer >= 0", val), -1;
    } else if (!strcmp(name, "--threads")) {
      if (parse_long(val, 1, REFSPH_MAX_THREADS, &lv))
        return snprintf(msg, MSG_LEN, "--threads is '%s', must be an integer from 1 to %d", val,
                        REFSPH_MAX_THREADS),
               -1;
      o->threads = (int)lv;
    } else if (!strcmp(name, "--mode")) {
      if ((o->mode = lookup(val, mode_names, 2)) < 0)
        return snprintf(msg, MSG_LEN, "--mode is '%s', must be symmetric or deterministic", val),
               -1;
    } else { /* --set */
      if (o->nsets >= MAX_SETS)
        return snprintf(msg, MSG_LEN, "more than %d --set options", MAX_SETS), -1;
      o->sets[o->nsets++] = val;
    }
  }
  if (o->help || o->list_fields) return 0;
  if (o->ics == NULL)
    return snprintf(msg, MSG_LEN, "--ics FILE is required (see refsph --help)"), -1;
  if (!o->has_t_end && o->steps == 0)
    return snprintf(msg, MSG_LEN, "one of --t-end T or --steps K is required"), -1;
  return 0;
}

/** @brief Apply one `--set NAME=VALUE` to @p p. @return 0, or -1 with @p msg set. */
static int apply_set(struct refsph_params *p, const char *set, char *msg) {
  const char *eq = strchr(set, '=');
  if (eq == NULL || eq == set)
    return snprintf(msg, MSG_LEN, "--set '%s' must be NAME=VALUE", set), -1;
  const size_t len = (size_t)(eq - set);
  const char *val = eq + 1;
  for (size_t k = 0; k < NPARAM_DEFS; k++) {
    const struct param_def *d = &param_defs[k];
    if (strlen(d->name) != len || strncmp(d->name, set, len) != 0) continue;
    char *field = (char *)p + d->offset;
    double dv;
    long lv;
    int idx;
    switch (d->kind) {
      case PK_DOUBLE:
        /* inf is allowed (h_max, dt_max): parse it apart from the finite numbers. */
        if (!strcmp(val, "inf") || !strcmp(val, "+inf"))
          dv = INFINITY;
        else if (parse_double(val, &dv))
          return snprintf(msg, MSG_LEN, "--set %s: '%s' is not a number", d->name, val), -1;
        memcpy(field, &dv, sizeof dv);
        return 0;
      case PK_INT:
        if (parse_long(val, -2147483647L, 2147483647L, &lv))
          return snprintf(msg, MSG_LEN, "--set %s: '%s' is not an integer", d->name, val), -1;
        idx = (int)lv;
        memcpy(field, &idx, sizeof idx);
        return 0;
      case PK_U64: {
        char *end;
        errno = 0;
        unsigned long long u = strtoull(val, &end, 10);
        if (val[0] == '\0' || val[0] == '-' || *end != '\0' || errno == ERANGE)
          return snprintf(msg, MSG_LEN, "--set %s: '%s' is not an integer >= 0", d->name, val),
                 -1;
        uint64_t u64 = (uint64_t)u;
        memcpy(field, &u64, sizeof u64);
        return 0;
      }
      case PK_KERNEL:
        if ((idx = lookup(val, kernel_names, 2)) < 0)
          return snprintf(msg, MSG_LEN, "--set kernel: '%s' must be cubic_spline or wendland_c2",
                          val),
                 -1;
        memcpy(field, &idx, sizeof idx);
        return 0;
      default: /* PK_MODE */
        if ((idx = lookup(val, mode_names, 2)) < 0)
          return snprintf(msg, MSG_LEN, "--set mode: '%s' must be symmetric or deterministic",
                          val),
                 -1;
        memcpy(field, &idx, sizeof idx);
        return 0;
    }
  }
  return snprintf(msg, MSG_LEN, "--set: unknown parameter '%.*s' (see refsph --help)",
                  (int)len, set),
         -1;
}

/** @brief Print the HDF5 names table as `field dataset U_M U_L U_t U_I U_T` lines. */
static void list_fields(double gamma) {
  size_t n;
  const struct io_field *t = io_field_table(&n);
  for (size_t k = 0; k < n; k++) {
    double e[5];
    io_field_exponents(&t[k], gamma, e);
    printf("%s %s %.17g %.17g %.17g %.17g %.17g\n", t[k].field, t[k].dataset, e[0], e[1], e[2],
           e[3], e[4]);
  }
}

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
        q.text = d->kind == PK_KERNEL ? (iv == 1 ? kernel_names[1] : kernel_names[0])
                                      : (iv == 1 ? mode_names[1] : mode_names[0]);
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

/** @brief Write the engine's current state as snapshot number r->written. */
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
  for (size_t k = 0; k < nt; k++) {
    if (k == IO_FIELD_ID || k == IO_FIELD_ENTROPY) continue;
    if (refsph_engine_get_field(r->e, t[k].field, r->buf[k]) != REFSPH_OK)
      return snprintf(msg, MSG_LEN, "cannot read field %s from the engine: %s", t[k].field,
                      refsph_errmsg(r->e)),
             -1;
    s.field[k] = r->buf[k];
  }
  char path[4096], err[MSG_LEN];
  snprintf(path, sizeof path, "%s/snapshot_%04d.hdf5", r->opt->out, r->written);
  if (io_write_snapshot(path, &s, err, sizeof err) != REFSPH_OK)
    return snprintf(msg, MSG_LEN, "%s", err), -1;
  if (!r->opt->quiet) printf("snapshot %s at t = %.9g\n", path, s.time);
  r->written++;
  r->io_time += now() - t0;
  return 0;
}

/** @brief Exit code for an engine status before the run (bad input) or during it. */
static int exit_code(int status, int before_run) {
  if (status == REFSPH_OK) return EXIT_OK;
  if (before_run && (status == REFSPH_EINVAL || status == REFSPH_EIO)) return EXIT_USAGE;
  return EXIT_FAILED;
}

/** @brief Time of intermediate output @p j of a run to --t-end with K >= 2 outputs. */
static double output_time(const struct options *o, double t_start, long j) {
  return t_start + (double)j * (o->t_end - t_start) / (double)(o->snapshots - 1);
}

/**
 * @brief Step the engine to the end, writing the snapshots on the way.
 *
 * With K = --snapshots >= 2, outputs 0 .. K-2 are intermediate: output j is due at
 * t_start + j (t_end - t_start)/(K-1) (the step is clamped to land on it), or
 * without --t-end after step round(j steps/(K-1)); output K-1 is the final state,
 * also when --steps ends a run to --t-end early. K = 1 writes the final state only.
 *
 * @return an exit code, with @p msg set on failure
 */
static int run_steps(struct run *r, char *msg) {
  const struct options *o = r->opt;
  const double t_start = refsph_engine_time(r->e);
  const long k_out = o->snapshots, n_mid = k_out >= 2 ? k_out - 1 : 0;
  long next = 0; /* next intermediate output */
  double wall = 0, tasked = 0, untasked = 0;
  long step = 0;
  for (;;) {
    const double t = refsph_engine_time(r->e);
    while (next < n_mid &&
           (o->has_t_end ? t >= output_time(o, t_start, next)
                         : 2 * step * n_mid >= 2 * next * o->steps - n_mid)) {
      if (write_snapshot(r, msg)) return EXIT_FAILED;
      next++;
    }
    if ((o->has_t_end && t >= o->t_end) || (o->steps > 0 && step >= o->steps)) break;

    /* The step: CFL (or fixed), clamped to the next output time and to t_end. */
    double dt = o->dt > 0 ? o->dt : refsph_engine_dt(r->e);
    double target = INFINITY;
    if (o->has_t_end) target = next < n_mid ? output_time(o, t_start, next) : o->t_end;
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
    struct refsph_step_stats st;
    if (refsph_engine_stats(r->e, &st) == REFSPH_OK) {
      wall += st.wall;
      tasked += st.tasked;
      untasked += st.untasked;
      if (!o->quiet)
        printf("step %6ld  t = %.9e  dt = %.3e  wall = %.3f ms  tasks = %d%s\n", step,
               refsph_engine_time(r->e), dt, 1e3 * st.wall, st.ntasks,
               st.rebuilt ? "  (rebuilt)" : "");
    }
  }
  if (k_out > 0 && write_snapshot(r, msg)) return EXIT_FAILED;
  r->n_steps = step;
  if (write_manifest(r, "complete", msg)) return EXIT_FAILED;
  printf("refsph: %ld steps, t = %.9g -> %.9g, %zu particles, %d thread%s (%s): engine %.3f s "
         "(%.3f ms/step; tasks %.3f s, other phases %.3f s), %d snapshots in %.3f s\n",
         step, t_start, refsph_engine_time(r->e), r->ics->n, r->params.threads,
         r->params.threads == 1 ? "" : "s", mode_names[r->params.mode == 1], wall,
         step ? 1e3 * wall / (double)step : 0.0, tasked, untasked, r->written, r->io_time);
  return EXIT_OK;
}

/** @brief Write all @p len bytes of @p buf to @p fd. @return 1, or 0 on failure. */
static int write_all(int fd, const void *buf, size_t len) {
  const char *p = buf;
  while (len > 0) {
    const ssize_t k = write(fd, p, len);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return 0;
    p += k;
    len -= (size_t)k;
  }
  return 1;
}

/** @brief Read exactly @p len bytes from @p fd into @p buf. @return 1, or 0 on failure. */
static int read_all(int fd, void *buf, size_t len) {
  char *p = buf;
  while (len > 0) {
    const ssize_t k = read(fd, p, len);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return 0;
    p += k;
    len -= (size_t)k;
  }
  return 1;
}

/** The arrays of struct io_ics, with the bytes per particle of each. */
#define ICS_ARRAYS(ics)                                                                     \
  {{(void **)&(ics)->id, sizeof(int64_t)}, {(void **)&(ics)->x, 3 * sizeof(double)},        \
   {(void **)&(ics)->v, 3 * sizeof(double)}, {(void **)&(ics)->m, sizeof(double)},          \
   {(void **)&(ics)->h, sizeof(double)}, {(void **)&(ics)->u, sizeof(double)}}

/** @brief In a child process: read the ICs and send status, message and arrays to @p fd. */
static void send_ics(int fd, const char *path) {
  struct io_ics c;
  char m[MSG_LEN] = "";
  const int status = io_read_ics(path, &c, m, sizeof m);
  int ok = write_all(fd, &status, sizeof status) && write_all(fd, m, sizeof m);
  if (ok && status == REFSPH_OK) {
    struct { void **a; size_t size; } arrays[] = ICS_ARRAYS(&c);
    ok = write_all(fd, &c, sizeof c);
    for (size_t k = 0; ok && k < sizeof arrays / sizeof arrays[0]; k++)
      ok = write_all(fd, *arrays[k].a, c.n * arrays[k].size);
  }
  _exit(ok ? 0 : 1);
}

/** @brief In this process: receive what send_ics sent. @return 1, or 0 if it broke off. */
static int receive_ics(int fd, struct io_ics *ics, int *status, char *m) {
  if (!read_all(fd, status, sizeof *status) || !read_all(fd, m, MSG_LEN)) return 0;
  m[MSG_LEN - 1] = '\0';
  if (*status != REFSPH_OK) return 1;
  if (!read_all(fd, ics, sizeof *ics)) return 0;
  struct { void **a; size_t size; } arrays[] = ICS_ARRAYS(ics);
  const size_t count = sizeof arrays / sizeof arrays[0];
  for (size_t k = 0; k < count; k++) *arrays[k].a = NULL;
  int ok = 1;
  for (size_t k = 0; ok && k < count; k++) {
    *arrays[k].a = malloc(ics->n * arrays[k].size);
    ok = *arrays[k].a != NULL && read_all(fd, *arrays[k].a, ics->n * arrays[k].size);
  }
  if (!ok) io_ics_clean(ics);
  return ok;
}

/**
 * @brief io_read_ics in a child process, the result sent back through a pipe.
 *
 * A corrupted file can make libhdf5 corrupt its own heap (fuzz_io.c keeps such an
 * input), which the C library cannot report and which aborts the process at some
 * later allocation. Reading in a child keeps that out of this process: the child
 * sends the status, the message and the arrays and exits; if it dies first, the file
 * gets a one-line message and exit 2, never a crash of refsph.
 */
static int read_ics_guarded(const char *path, struct io_ics *ics, char *msg, size_t len) {
  int fds[2];
  if (pipe(fds) != 0) return io_read_ics(path, ics, msg, len);
  fflush(NULL);
  const pid_t pid = fork();
  if (pid < 0) {
    close(fds[0]);
    close(fds[1]);
    return io_read_ics(path, ics, msg, len);
  }
  if (pid == 0) {
    close(fds[0]);
    send_ics(fds[1], path);
  }
  close(fds[1]);
  int status = REFSPH_EIO, st = 0;
  char m[MSG_LEN];
  const int ok = receive_ics(fds[0], ics, &status, m);
  close(fds[0]);
  while (waitpid(pid, &st, 0) < 0 && errno == EINTR) continue;
  if (!ok) {
    if (WIFSIGNALED(st))
      snprintf(msg, len, "%.900s: the HDF5 library crashed reading it (signal %d): the "
               "file is corrupted", path, WTERMSIG(st));
    else
      snprintf(msg, len, "%.900s: could not be read (the reading process stopped)", path);
    return REFSPH_EIO;
  }
  if (status != REFSPH_OK) snprintf(msg, len, "%s", m);
  return status;
}

/** @brief Report @p msg on stderr and return @p code. */
static int fail(int code, const char *msg) {
  fprintf(stderr, "refsph: %s\n", msg);
  return code;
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
  if (opt.has_t_end && !(opt.t_end > t_start)) {
    snprintf(msg, sizeof msg, "--t-end %.17g is not after the start time %.17g of %s",
             opt.t_end, t_start, opt.ics);
    code = fail(EXIT_USAGE, msg);
    goto done;
  }
  status = refsph_engine_create(&params, ics.n, ics.id, ics.x, ics.v, ics.m, ics.h, ics.u, &r.e,
                                msg, sizeof msg);
  if (status != REFSPH_OK) {
    code = fail(exit_code(status, 1), msg);
    goto done;
  }
  refsph_engine_set_time(r.e, t_start);
  /* The output directory is checked (and locked) before anything is computed. */
  if (opt.snapshots > 0) {
    if (outdir_prepare(&od, opt.out, opt.overwrite, msg)) {
      code = fail(EXIT_USAGE, msg);
      goto done;
    }
    r.od = &od;
  }
  const double t_init = now();
  if ((status = refsph_engine_initialise(r.e)) != REFSPH_OK) {
    snprintf(msg, sizeof msg, "initialising at t = %.17g: %s", t_start, refsph_errmsg(r.e));
    code = fail(exit_code(status, 1), msg);
    goto done;
  }
  if (!opt.quiet)
    printf("refsph: %s: %zu particles, %dD, box %g x %g x %g; read %.3f s, initialised %.3f s\n",
           opt.ics, ics.n, ics.dim, ics.box[0], ics.box[1], ics.box[2], t_init - t_read,
           now() - t_init);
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
  outdir_release(&od);
  free(command);
  for (int k = 0; k < IO_FIELD_COUNT; k++) free(r.buf[k]);
  refsph_engine_destroy(r.e);
  io_ics_clean(&ics);
  return code;
}
