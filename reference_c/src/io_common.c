/**
 * @file io_common.c
 * @brief Messages and HDF5 handle helpers shared by the HDF5 reader and writer
 * (io_internal.h).
 */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L
#endif

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "io_internal.h"

/** State of the walk that picks HDF5's most specific error description. */
struct h5_walk {
  char *buf;  /*!< receives the description */
  size_t len; /*!< its size */
};

/** @brief H5Ewalk2 callback: keep the innermost description. */
static herr_t h5_walk_cb(unsigned n, const H5E_error2_t *err, void *data) {
  struct h5_walk *w = data;
  if (n == 0 && err->desc != NULL) snprintf(w->buf, w->len, "%s", err->desc);
  return 0;
}

int io_fail(const struct io_ctx *c, int code, int h5, const char *fmt, ...) {
  char text[384], hdf[256] = "";
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(text, sizeof text, fmt, ap);
  va_end(ap);
  if (h5) {
    struct h5_walk w = {hdf, sizeof hdf};
    H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, h5_walk_cb, &w);
  }
  H5Eclear2(H5E_DEFAULT);
  if (c->errbuf != NULL && c->errlen > 0) {
    if (hdf[0] != '\0')
      snprintf(c->errbuf, c->errlen, "%s: %s (HDF5: %s)", c->path, text, hdf);
    else
      snprintf(c->errbuf, c->errlen, "%s: %s", c->path, text);
  }
  return code;
}

const char *io_fmt(char *buf, double value) {
  if (isnan(value)) return strcpy(buf, "nan");
  if (isinf(value)) return strcpy(buf, value > 0 ? "inf" : "-inf");
  if (value == floor(value) && fabs(value) < 1e16) {
    snprintf(buf, 32, "%.0f", value == 0.0 ? 0.0 : value);
    return buf;
  }
  for (int prec = 1; prec <= 17; prec++) {
    snprintf(buf, 32, "%.*g", prec, value);
    if (strtod(buf, NULL) == value) break;
  }
  return buf;
}

void h5_close(hid_t *id) {
  if (*id < 0) return;
  switch (H5Iget_type(*id)) {
    case H5I_FILE: H5Fclose(*id); break;
    case H5I_GROUP: H5Gclose(*id); break;
    case H5I_DATASET: H5Dclose(*id); break;
    case H5I_ATTR: H5Aclose(*id); break;
    case H5I_DATASPACE: H5Sclose(*id); break;
    case H5I_DATATYPE: H5Tclose(*id); break;
    case H5I_GENPROP_LST: H5Pclose(*id); break;
    default: break;
  }
  *id = H5I_INVALID_HID;
}
