/**
 * @file refsph_options.c
 * @brief The `refsph` program's command line (refsph_options.h): option parsing, the
 * `--help` text, `--set NAME=VALUE` and `--list-fields`.
 */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L
#endif

#include "refsph_options.h"

#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "io.h"

#define PARAM(name, kind) {#name, kind, offsetof(struct refsph_params, name)}
/** Every settable parameter; dim and box come from the initial conditions. */
const struct param_def param_defs[] = {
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
    PARAM(integrator, PK_INTEGRATOR),
    PARAM(limiter, PK_INT),
    PARAM(dt_min, PK_DOUBLE),
};
#undef PARAM
_Static_assert(sizeof param_defs / sizeof param_defs[0] == NPARAM_DEFS,
               "NPARAM_DEFS is the number of entries of param_defs");

const char *const kernel_names[2] = {[REFSPH_KERNEL_CUBIC_SPLINE] = "cubic_spline",
                                     [REFSPH_KERNEL_WENDLAND_C2] = "wendland_c2"};
const char *const mode_names[2] = {[REFSPH_MODE_SYMMETRIC] = "symmetric",
                                   [REFSPH_MODE_DETERMINISTIC] = "deterministic"};
const char *const integrator_names[2] = {[REFSPH_INTEGRATOR_GLOBAL] = "global",
                                         [REFSPH_INTEGRATOR_BINS] = "bins"};
/** --output-precision names, indexed by enum io_precision. */
static const char *const precision_names[] = {[IO_PRECISION_FLOAT64] = "float64",
                                              [IO_PRECISION_FLOAT32] = "float32"};

void usage(FILE *fp) {
  fprintf(fp,
          "usage: refsph --ics FILE (--t-end T | --steps K) [options]\n"
          "       refsph --list-fields | --help\n"
          "\n"
          "Run the C task engine (Minimal SPH) from SWIFT-format initial conditions and\n"
          "write SWIFT-format snapshots <out>/snapshot_NNNN.hdf5, the first at the start\n"
          "time (the ICs' /Header Time, else 0), the last at the end.\n"
          "\n"
          "  --ics FILE           initial conditions (HDF5); a snapshot of refsph or jaxsph\n"
          "                       is a restart file: the run continues from it with its\n"
          "                       integrator, time line and output series (from refsph's:\n"
          "                       bit for bit as the run that wrote it)\n"
          "  --t-end T            run until time T; with integrator = bins (the default) the\n"
          "                       time line runs from the start time to T (a restart file:\n"
          "                       its own end, the default); global: the step is clamped\n"
          "  --steps K            run at most K steps\n"
          "  --dt DT              fixed time step instead of the CFL/h-change step (needs\n"
          "                       --set integrator=global)\n"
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
          "  --output-precision P float64 (default) or float32: with float32 every\n"
          "                       floating-point particle dataset except Coordinates is\n"
          "                       stored as 32-bit floats (rounded to nearest), as SWIFT\n"
          "                       writes them (/Header OutputPrecision); such a snapshot\n"
          "                       is not a restart file (--ics reads it as plain ICs)\n"
          "  --set NAME=VALUE     set a run parameter (repeatable); NAME is one of\n"
          "                       ");
  for (size_t k = 0; k < NPARAM_DEFS; k++)
    fprintf(fp, "%s%s", param_defs[k].name, k + 1 < NPARAM_DEFS ? ", " : "\n");
  fprintf(fp,
          "  --log FILE           write one line per step to FILE (flushed after each):\n"
          "                       # step time dt bin_min bin_max updates wakeups\n"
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

int parse_options(int argc, char **argv, struct options *o, char *msg) {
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
    static const char *const with_value[] = {"--ics",   "--t-end", "--steps",     "--dt",
                                             "--threads", "--mode", "--out",     "--snapshots",
                                             "--set",   "--log",   "--output-precision"};
    if (lookup(name, with_value, (int)(sizeof with_value / sizeof with_value[0])) < 0)
      return snprintf(msg, MSG_LEN, "unknown option %s (see refsph --help)", arg), -1;
    if (val == NULL) {
      if (i + 1 >= argc) return snprintf(msg, MSG_LEN, "%s needs a value", name), -1;
      val = argv[++i];
    }
    long lv;
    if (!strcmp(name, "--ics")) {
      o->ics = val;
    } else if (!strcmp(name, "--log")) {
      if (val[0] == '\0') return snprintf(msg, MSG_LEN, "--log is empty"), -1;
      o->log = val;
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
    } else if (!strcmp(name, "--output-precision")) {
      if ((o->output_precision = lookup(val, precision_names, 2)) < 0)
        return snprintf(msg, MSG_LEN, "--output-precision is '%s', must be float32 or float64",
                        val),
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
  return 0;
}

int apply_set(struct refsph_params *p, const char *set, char *msg) {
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
      case PK_INTEGRATOR:
        if ((idx = lookup(val, integrator_names, 2)) < 0)
          return snprintf(msg, MSG_LEN, "--set integrator: '%s' must be bins or global", val),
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

void list_fields(double gamma) {
  size_t n;
  const struct io_field *t = io_field_table(&n);
  for (size_t k = 0; k < n; k++) {
    double e[5];
    io_field_exponents(&t[k], gamma, e);
    printf("%s %s %.17g %.17g %.17g %.17g %.17g\n", t[k].field, t[k].dataset, e[0], e[1], e[2],
           e[3], e[4]);
  }
}

int set_given(const struct options *o, const char *name) {
  const size_t len = strlen(name);
  for (int k = 0; k < o->nsets; k++)
    if (strncmp(o->sets[k], name, len) == 0 && o->sets[k][len] == '=') return 1;
  return 0;
}
