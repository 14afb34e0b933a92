/**
 * @file io.h
 * @brief SWIFT-compatible HDF5 initial conditions (read) and snapshots (write).
 *
 * The layout is the one of docs/formats.md: initial conditions as SWIFT
 * reads them (`/Header`, `/Units`, `/PartType0` with singular or plural names) and
 * snapshots as swiftsimio loads them (every numeric attribute a 1-, 3- or 7-element
 * array, five unit exponents on each dataset). The module works on plain arrays, so
 * it does not depend on the engine's internals; the `refsph` program (main.c) moves
 * arrays between this module and the engine.
 *
 * Every fallible function returns REFSPH_OK or an error code of refsph.h
 * (REFSPH_EINVAL for bad content, REFSPH_EIO for a file that cannot be opened,
 * read or written, REFSPH_ENOMEM) and writes a one-line message naming the file, the
 * group/dataset/attribute and, where there is one, the particle id into @p errbuf.
 * Nothing here prints, exits or aborts. HDF5's automatic error printing is switched
 * off; HDF5's own description of a failure is folded into the message.
 *
 * Not thread-safe (the serial HDF5 library is not): call from one thread.
 *
 * Implemented by direction: io_read.c (initial conditions), io_write.c (snapshots),
 * with the names tables in io_fields.c and the shared helpers in io_common.c
 * (io_internal.h).
 */
#ifndef REFSPH_IO_H
#define REFSPH_IO_H

#include <stddef.h>
#include <stdint.h>

#include "refsph.h"

/** Code units in cgs, as in a file's `/Units` group (all 1 by default). */
struct io_units {
  double mass;        /*!< `Unit mass in cgs (U_M)`, g */
  double length;      /*!< `Unit length in cgs (U_L)`, cm */
  double time;        /*!< `Unit time in cgs (U_t)`, s */
  double current;     /*!< `Unit current in cgs (U_I)`, A */
  double temperature; /*!< `Unit temperature in cgs (U_T)`, K */
};

/** Indices of the HDF5 names table (io_field_table()), in the order of jaxsph/io.py. */
enum io_field_index {
  IO_FIELD_X = 0,
  IO_FIELD_V,
  IO_FIELD_M,
  IO_FIELD_H,
  IO_FIELD_U,
  IO_FIELD_ID,
  IO_FIELD_V_SNAPSHOT,
  IO_FIELD_RHO,
  IO_FIELD_PRESSURE,
  IO_FIELD_ENTROPY,
  IO_FIELD_A_HYDRO,
  IO_FIELD_U_DT,
  IO_FIELD_H_DT,
  IO_FIELD_V_SIG,
  IO_FIELD_SOUNDSPEED,
  IO_FIELD_RHO_DH,
  IO_FIELD_WCOUNT,
  IO_FIELD_WCOUNT_DH,
  IO_FIELD_DIV_V,
  IO_FIELD_ROT_V,
  IO_FIELD_F_GRADH,
  IO_FIELD_BALSARA,
  IO_FIELD_V_FULL,
  IO_FIELD_U_FULL,
  IO_FIELD_TIME_BIN,
  IO_FIELD_COUNT
};

/** Storage types of `/PartType0` datasets. */
enum io_field_type {
  IO_TYPE_DOUBLE = 0, /*!< 64-bit IEEE float */
  IO_TYPE_ID,         /*!< ParticleIDs: unsigned 64-bit (signed if an id is negative) */
  IO_TYPE_INT8,       /*!< TimeBins: signed 8-bit, passed as doubles holding integers */
};

/**
 * Storage precision of a snapshot's floating-point particle datasets (`refsph
 * --output-precision`, `/Header OutputPrecision`), as SWIFT writes them: with
 * IO_PRECISION_FLOAT32 every floating-point dataset except `Coordinates` is 32-bit
 * IEEE (each double rounded to the nearest float); integer datasets and attributes
 * are unchanged. Such a file is not a restart file (io_is_restart).
 */
enum io_precision {
  IO_PRECISION_FLOAT64 = 0, /*!< every floating-point dataset 64-bit (the default) */
  IO_PRECISION_FLOAT32,     /*!< 32-bit, except Coordinates */
};

/** @brief The name of @p precision ("float64", "float32"), as `OutputPrecision` holds it. */
const char *io_precision_name(int precision);

/** Initial conditions read from a file; arrays are owned (free with io_ics_clean). */
struct io_ics {
  size_t n;             /*!< number of gas particles, >= 1 */
  int dim;              /*!< `Dimension` (1, 2, 3; 3 if the attribute is missing) */
  double box[3];        /*!< `BoxSize` (a scalar gives a cube) */
  int has_time;         /*!< nonzero if `/Header` had a `Time` attribute */
  double time;          /*!< `Time` (0 if missing), so that a snapshot restarts a run */
  int has_units;        /*!< nonzero if the file had a `/Units` group */
  struct io_units units; /*!< the file's units (all 1 if missing) */
  int64_t *id;          /*!< `ParticleIDs` (n), unique */
  double *x;            /*!< `Coordinates` (n*3, row-major) */
  double *v;            /*!< `Velocities` (n*3, row-major) */
  double *m;            /*!< `Masses` (n) */
  double *h;            /*!< `SmoothingLength` or `SmoothingLengths` (n) */
  double *u;            /*!< `InternalEnergy` or `InternalEnergies` (n) */
  /* A restart file (io_is_restart) also fills what follows; zero/NULL otherwise. */
  int restart;          /*!< nonzero: the file holds the whole state (formats.md §2) */
  int integrator;       /*!< enum refsph_integrator of `/Header Integrator` */
  int64_t tick;         /*!< `IntegerTime` */
  double time_begin;    /*!< `TimeLineBegin` (NaN: the run had no time line) */
  double time_end;      /*!< `TimeLineEnd` (NaN: the run had no time line) */
  double dt;            /*!< `TimeStep` */
  double *field[IO_FIELD_COUNT]; /*!< every state row of the table by enum io_field_index
                                    (n or n*3 doubles; IO_FIELD_V from PredictedVelocities,
                                    TimeBins as doubles); NULL for IO_FIELD_ID, IO_FIELD_ENTROPY,
                                    IO_FIELD_V_SNAPSHOT and the IC rows x, m, h, u (in the
                                    arrays above) */
};



/** One row of the HDF5 names table: engine field <-> `/PartType0` dataset. */
struct io_field {
  const char *field;          /*!< field name of docs/conventions.md ("entropy" is derived) */
  const char *dataset;        /*!< snapshot dataset name in `/PartType0` */
  const char *ic_dataset;     /*!< SWIFT's initial-conditions name, NULL if ICs lack it */
  int components;             /*!< 1 or 3 */
  double exponent[5];         /*!< unit exponents U_M, U_L, U_t, U_I, U_T ... */
  double gamma_exponent[5];   /*!< ... plus gamma times these (only entropy has any) */
  const char *description;    /*!< `Description` attribute */
  int type;                   /*!< enum io_field_type (set for ids and bins only) */
};

/** Kinds of `/Parameters` values. */
enum io_param_type {
  IO_PARAM_STRING = 0, /*!< a fixed-length string attribute */
  IO_PARAM_DOUBLE,     /*!< 1..3 doubles */
  IO_PARAM_INT,        /*!< 1..3 64-bit integers */
};

/** A `/Parameters` entry of a snapshot. */
struct io_param {
  const char *name; /*!< attribute name */
  int type;         /*!< enum io_param_type */
  int count;        /*!< number of values (1..3) for numbers */
  const char *text; /*!< the string (IO_PARAM_STRING) */
  double d[3];      /*!< the doubles (IO_PARAM_DOUBLE) */
  int64_t i[3];     /*!< the integers (IO_PARAM_INT) */
};

/** What a snapshot holds; arrays are borrowed, in one particle order. */
struct io_snapshot {
  size_t n;                    /*!< number of particles, >= 1 */
  double time;                 /*!< `Time` */
  double dt;                   /*!< `TimeStep`: the step the state asks for next */
  int error_code;              /*!< `ErrorCode` (0; jaxsph's ErrorCode bits) */
  const char *integrator;      /*!< `Integrator`: "bins" or "global" (NULL: "global") */
  int64_t tick;                /*!< `IntegerTime`: the engine's current tick */
  double time_begin;           /*!< `TimeLineBegin` (NaN: no time line) */
  double time_end;             /*!< `TimeLineEnd` (NaN: no time line) */
  struct refsph_params params; /*!< dim, box and the `/HydroScheme` entries */
  struct io_units units;       /*!< written to `/Units` and `/InternalCodeUnits` */
  const int64_t *id;           /*!< ParticleIDs (n) */
  const double *field[IO_FIELD_COUNT]; /*!< by enum io_field_index: n or n*3 doubles; the
                                          IO_FIELD_ID slot is unused, IO_FIELD_ENTROPY may
                                          be NULL (then (gamma-1) u rho^(1-gamma) is
                                          written, 0 where rho <= 0), IO_FIELD_V_SNAPSHOT
                                          may be NULL (then `Velocities` = v, the global
                                          step's convention); IO_FIELD_TIME_BIN holds
                                          integers 0..127 (written as int8) */
  const struct io_param *parameters; /*!< `/Parameters` entries (may be NULL) */
  size_t nparameters;                /*!< number of entries in @c parameters */
  int precision;                     /*!< enum io_precision (0: float64) */
};

/** @brief Set all five units to 1 (cgs). */
void io_units_default(struct io_units *u);

/**
 * @brief The HDF5 names table (one row per snapshot dataset, enum io_field_index order).
 * @param count receives the number of rows (IO_FIELD_COUNT); may be NULL
 * @return the table (static storage)
 */
const struct io_field *io_field_table(size_t *count);

/**
 * @brief Unit exponents of a table row for adiabatic index @p gamma:
 * exponent[k] + gamma * gamma_exponent[k] (as jaxsph/io.py computes them).
 * @param f a row of io_field_table()
 * @param gamma adiabatic index
 * @param out receives U_M, U_L, U_t, U_I, U_T exponents
 */
void io_field_exponents(const struct io_field *f, double gamma, double out[5]);

/**
 * @brief Read SWIFT initial conditions (or a snapshot) into @p ics.
 * @param path the HDF5 file
 * @param ics receives the particles; zeroed first, and left empty on failure
 * @param errbuf,errlen receive the message on failure (may be NULL/0)
 * @return REFSPH_OK, REFSPH_EIO (missing, unreadable, not HDF5, truncated),
 *         REFSPH_EINVAL (missing group/dataset/attribute, wrong shape or type,
 *         inconsistent lengths, N = 0, non-finite or out-of-range values, a
 *         Dimension the data contradicts, duplicate ids) or REFSPH_ENOMEM
 */
int io_read_ics(const char *path, struct io_ics *ics, char *errbuf, size_t errlen);

/**
 * @brief Whether @p path is a restart file: a snapshot holding every dataset of the
 * table (the whole state, formats.md §2 "Restart files") and the `/Header` attributes
 * `Integrator`, `IntegerTime`, `TimeLineBegin`, `TimeLineEnd` and `TimeStep`, with
 * every floating-point dataset of the table stored in 64 bits (a float32 snapshot,
 * enum io_precision, holds rounded values: it is ordinary initial conditions).
 * io_read_ics reads such a file's state into io_ics.restart and io_ics.field.
 * @return 1 yes, 0 no (including a file that cannot be opened)
 */
int io_is_restart(const char *path);

/**
 * @brief Whether row @p k of the table is read into io_ics.field of a restart: every
 * particle field of the state except the IC arrays x, m, h, u and id (v is, from
 * `PredictedVelocities`), i.e. not the written-only rows (Entropies, Velocities).
 */
int io_is_restart_row(int k);

/** @brief Free the arrays of @p ics and zero it; accepts NULL and a zeroed struct. */
void io_ics_clean(struct io_ics *ics);

/**
 * @brief Write a swiftsimio-readable snapshot atomically.
 *
 * Writes `<path>.tmp`, closes it, then rename(2)s it to @p path; on any failure the
 * temporary file is removed and an existing file at @p path is left untouched.
 * Objects are created without time stamps, so equal inputs give identical files.
 *
 * @param path final file name
 * @param s the snapshot (validated: n >= 1, no NULL array)
 * @param errbuf,errlen receive the message on failure (may be NULL/0)
 * @return REFSPH_OK, REFSPH_EINVAL, REFSPH_EIO or REFSPH_ENOMEM
 */
int io_write_snapshot(const char *path, const struct io_snapshot *s, char *errbuf,
                      size_t errlen);

#endif /* REFSPH_IO_H */
