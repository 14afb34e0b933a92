/**
 * @file error.c
 * @brief Error messages: formatting into the engine's buffer.
 */
#include "error.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int error_set(struct error *err, int code, const char *fmt, ...) {
  if (err == NULL) return code;
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(err->msg, sizeof err->msg, fmt, ap);
  va_end(ap);
  err->code = code;
  return code;
}

void error_clear(struct error *err) {
  if (err == NULL) return;
  err->code = REFSPH_OK;
  err->msg[0] = '\0';
}

/** @brief Shortest "%.{p}g" text of @p value that reads back exactly. */
static void error_shortest(char *buf, double value) {
  for (int prec = 1; prec <= 17; prec++) {
    snprintf(buf, 32, "%.*g", prec, value);
    if (strtod(buf, NULL) == value) return;
  }
}

char *error_fmt(char *buf, double value) {
  if (isnan(value)) {
    snprintf(buf, 32, "nan");
  } else if (isinf(value)) {
    snprintf(buf, 32, value > 0 ? "inf" : "-inf");
  } else if (value == floor(value) && fabs(value) < 1e16) {
    snprintf(buf, 32, "%.0f", value == 0.0 ? 0.0 : value); /* no "-0" */
  } else {
    error_shortest(buf, value);
  }
  return buf;
}

char *error_repr(char *buf, double value) {
  if (isnan(value) || isinf(value)) return error_fmt(buf, value);
  error_shortest(buf, value);
  /* Python writes a float without exponent or point with a trailing ".0". */
  if (strpbrk(buf, ".en") == NULL) strncat(buf, ".0", 31 - strlen(buf));
  return buf;
}

void error_copy(char *dst, size_t len, const char *src) {
  if (dst == NULL || len == 0) return;
  snprintf(dst, len, "%s", src);
}
