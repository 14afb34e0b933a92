/**
 * @file refsph_options.h
 * @brief The `refsph` program's command line (refsph_options.c): the options, the
 * `--help` text, the `--set` parameters and the `--list-fields` table. The run itself
 * is main.c's; reading the initial conditions refsph_ics.c's.
 *
 * Nothing here exits: a bad option gives -1 and a one-line message, which main.c
 * prints with exit code 2.
 */
#ifndef REFSPH_OPTIONS_H
#define REFSPH_OPTIONS_H

#include <stddef.h>
#include <stdio.h>

#include "outdir.h"
#include "refsph.h"

/** Length of message buffers. */
#define MSG_LEN OUTDIR_MSG_LEN

/** Most `--set` options on one command line. */
#define MAX_SETS 64

/** Kinds of run parameters that `--set` can change. */
enum param_kind { PK_DOUBLE, PK_INT, PK_U64, PK_KERNEL, PK_MODE, PK_INTEGRATOR };

/** A run parameter: name (as jaxsph's Params), kind and place in struct refsph_params. */
struct param_def {
  const char *name; /*!< `--set` name and `/Parameters` attribute */
  int kind;         /*!< enum param_kind */
  size_t offset;    /*!< offsetof(struct refsph_params, ...) */
};

/** Number of settable parameters (param_defs). */
#define NPARAM_DEFS 19

/** Every settable parameter; dim and box come from the initial conditions. */
extern const struct param_def param_defs[NPARAM_DEFS];

/** Kernel and mode names, indexed by enum refsph_kernel and enum refsph_mode. */
extern const char *const kernel_names[2];
extern const char *const mode_names[2];
/** Integrator names, indexed by enum refsph_integrator (the `Integrator` attribute too). */
extern const char *const integrator_names[2];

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
  int output_precision;       /*!< --output-precision: enum io_precision (default float64) */
  const char *sets[MAX_SETS]; /*!< --set NAME=VALUE */
  int nsets;                  /*!< number of --set */
  const char *log;            /*!< --log FILE (NULL: none) */
  int quiet;                  /*!< --quiet */
  int overwrite;              /*!< --overwrite */
  int list_fields;            /*!< --list-fields */
  int help;                   /*!< --help */
};

/** @brief Print the usage text (`refsph --help`) to @p fp. */
void usage(FILE *fp);

/**
 * @brief Parse the command line into @p o.
 * @return 0, or -1 with a message in @p msg (MSG_LEN chars)
 */
int parse_options(int argc, char **argv, struct options *o, char *msg);

/** @brief Apply one `--set NAME=VALUE` to @p p. @return 0, or -1 with @p msg set. */
int apply_set(struct refsph_params *p, const char *set, char *msg);

/** @brief Whether one of the --set options names parameter @p name. */
int set_given(const struct options *o, const char *name);

/** @brief Print the HDF5 names table as `field dataset U_M U_L U_t U_I U_T` lines. */
void list_fields(double gamma);

#endif /* REFSPH_OPTIONS_H */
