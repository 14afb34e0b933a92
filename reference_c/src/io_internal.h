/**
 * @file io_internal.h
 * @brief What the HDF5 reader (io_read.c) and writer (io_write.c) share: the unit
 * attribute names of io_fields.c, the message context and HDF5 handle helpers of
 * io_common.c. Private to the io_*.c files (it needs hdf5.h).
 */
#ifndef REFSPH_IO_INTERNAL_H
#define REFSPH_IO_INTERNAL_H

#include <stddef.h>

#include <hdf5.h>

#include "io.h"

/** Number of particle types of a SWIFT header (NumPart_* arrays). */
#define IO_NTYPES 7

/** Names of the five `/Units` attributes, in U_M, U_L, U_t, U_I, U_T order. */
extern const char *const io_unit_attr_names[5];
/** Names of the five unit exponent attributes of a snapshot dataset. */
extern const char *const io_unit_exp_names[5];
/** The cgs unit each of the five stands for ("g", "cm", ...). */
extern const char *const io_unit_cgs_names[5];

/** @brief The five units of @p u as an array in U_M, U_L, U_t, U_I, U_T order. */
void io_units_array(const struct io_units *u, double out[5]);

/** Where a message goes and which file it is about. */
struct io_ctx {
  const char *path; /*!< file the message names */
  char *errbuf;     /*!< message buffer (may be NULL) */
  size_t errlen;    /*!< its size */
};

/**
 * @brief Set the message "<path>: <text>" and return @p code.
 * @param h5 nonzero: append HDF5's description of the error on its stack
 */
int io_fail(const struct io_ctx *c, int code, int h5, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

/**
 * @brief Format a value as the engine's and Python's messages do (error_fmt in error.c,
 * jaxsph/checks.py `fmt`): an integer below 1e16 without a fraction, otherwise the
 * shortest text that reads back to the same double ("0.1", "1e-05", "nan", "-inf").
 * @param buf at least 32 chars
 */
const char *io_fmt(char *buf, double value);

/** @brief Close an HDF5 identifier of any kind if it is valid, and invalidate it. */
void h5_close(hid_t *id);

#endif /* REFSPH_IO_INTERNAL_H */
