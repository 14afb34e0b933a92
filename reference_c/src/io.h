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
};

/** Indices of the HDF5 names table (io_field_table()), in the order of jaxsph/io.py. */
enum io_field_index {
  IO_FIELD_X = 0,
  IO_FIELD_V,
  IO_FIELD_M,
  IO_FIELD_H,
  IO_FIELD_U,
  IO_FIELD_ID,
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
  IO_FIELD_COUNT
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
  struct refsph_params params; /*!< dim, box and the `/HydroScheme` entries */
  struct io_units units;       /*!< written to `/Units` and `/InternalCodeUnits` */
  const int64_t *id;           /*!< ParticleIDs (n) */
  const double *field[IO_FIELD_COUNT]; /*!< by enum io_field_index: n or n*3 doubles; the
                                          IO_FIELD_ID slot is unused, IO_FIELD_ENTROPY may
                                          be NULL (then (gamma-1) u rho^(1-gamma) is
                                          written, 0 where rho <= 0) */
  const struct io_param *parameters; /*!< `/Parameters` entries (may be NULL) */
  size_t nparameters;                /*!< number of entries in @c parameters */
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
