/**
 * @file error.h
 * @brief Error messages of the library: a status code plus a one-line message kept in
 * a buffer that refsph_errmsg() returns. Nothing here prints, exits or aborts.
 */
#ifndef REFSPH_ERROR_H
#define REFSPH_ERROR_H

#include <stddef.h>

#include "refsph.h"

/** Length of a message buffer, including the terminating NUL. */
#define ERROR_MSG_LEN 512

/** A status code and its message. */
struct error {
  int code;                /*!< enum refsph_status of the last failure */
  char msg[ERROR_MSG_LEN]; /*!< its message ("" if none) */
};

/**
 * @brief Record a failure: format the message into @p err and return @p code.
 * @param err where to store (may be NULL: only the code is returned)
 * @param code enum refsph_status
 * @param fmt printf format
 * @return code
 */
int error_set(struct error *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/** @brief Clear @p err (code REFSPH_OK, empty message). */
void error_clear(struct error *err);

/**
 * @brief Format a double as Python's messages do (jaxsph/checks.py `fmt`): an integer
 * value below 1e16 without a fraction ("2"), otherwise the shortest text that reads
 * back to the same double ("0.1", "1e-05", "nan", "inf").
 * @param buf output buffer of at least 32 chars
 * @param value the value
 * @return buf
 */
char *error_fmt(char *buf, double value);

/**
 * @brief Format a double as Python's repr() does ("2.0", "0.1", "1e-05").
 * @param buf output buffer of at least 32 chars
 * @param value the value
 * @return buf
 */
char *error_repr(char *buf, double value);

/** @brief Copy @p src into @p dst of size @p len (NUL-terminated; no-op if len = 0). */
void error_copy(char *dst, size_t len, const char *src);

#endif /* REFSPH_ERROR_H */
