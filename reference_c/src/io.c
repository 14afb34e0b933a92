/**
 * @file io.c
 * @brief SWIFT-compatible HDF5 initial conditions and snapshots (see io.h).
 *
 * Layout: ../shared/spec/formats.md; SWIFT's reader and writer and what swiftsimio
 * needs: ../shared/research/swift-physics.md §5. The HDF5 names table below is the
 * C engine's only list of snapshot datasets; jaxsph/io.py keeps its own, and a test
 * compares the two through `refsph --list-fields`.
 */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L
#endif

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include <hdf5.h>

#include "io.h"

/** Unit exponents (U_M, U_L, U_t, U_I, U_T) of the quantities in the table. */
#define EXP_NONE {0, 0, 0, 0, 0}
#define EXP_LENGTH {0, 1, 0, 0, 0}
#define EXP_VELOCITY {0, 1, -1, 0, 0}
#define EXP_MASS {1, 0, 0, 0, 0}
#define EXP_ENERGY_PER_MASS {0, 2, -2, 0, 0}
#define EXP_DENSITY {1, -3, 0, 0, 0}
#define EXP_PRESSURE {1, -1, -2, 0, 0}
#define EXP_ACCELERATION {0, 1, -2, 0, 0}
#define EXP_POWER_PER_MASS {0, 2, -3, 0, 0}
#define EXP_FREQUENCY {0, 0, -1, 0, 0}

/**
 * The HDF5 names table: field <-> dataset (snapshot and IC names) <-> unit exponents
 * <-> description. Rows, order, exponents and descriptions equal jaxsph/io.py's
 * `HDF5_FIELDS` (tests/test_refsph.py compares `refsph --list-fields` with it).
 * Exponents are SWIFT's, the same in every dimension (a 1D density is still M L^-3).
 */
static const struct io_field io_fields[IO_FIELD_COUNT] = {
    [IO_FIELD_X] = {"x", "Coordinates", "Coordinates", 3, EXP_LENGTH, EXP_NONE,
                    "Co-moving positions of the particles"},
    [IO_FIELD_V] = {"v", "Velocities", "Velocities", 3, EXP_VELOCITY, EXP_NONE,
                    "Peculiar velocities of the particles at the snapshot time"},
    [IO_FIELD_M] = {"m", "Masses", "Masses", 1, EXP_MASS, EXP_NONE, "Masses of the particles"},
    [IO_FIELD_H] = {"h", "SmoothingLengths", "SmoothingLength", 1, EXP_LENGTH, EXP_NONE,
                    "Smoothing lengths h = 2 sigma of the kernel (Dehnen & Aly 2012); "
                    "support radius gamma_K h"},
    [IO_FIELD_U] = {"u", "InternalEnergies", "InternalEnergy", 1, EXP_ENERGY_PER_MASS, EXP_NONE,
                    "Specific internal energies of the particles"},
    [IO_FIELD_ID] = {"id", "ParticleIDs", "ParticleIDs", 1, EXP_NONE, EXP_NONE,
                     "Unique IDs of the particles"},
    [IO_FIELD_RHO] = {"rho", "Densities", NULL, 1, EXP_DENSITY, EXP_NONE,
                      "Densities of the particles"},
    [IO_FIELD_PRESSURE] = {"pressure", "Pressures", NULL, 1, EXP_PRESSURE, EXP_NONE,
                           "Pressures P = (gamma - 1) rho u of the particles"},
    /* A = P / rho^gamma: M^(1 - gamma) L^(3 gamma - 1) t^-2. */
    [IO_FIELD_ENTROPY] = {"entropy", "Entropies", NULL, 1, EXP_PRESSURE, {-1, 3, 0, 0, 0},
                          "Entropic functions A = P / rho^gamma = (gamma - 1) u "
                          "rho^(1 - gamma) of the particles"},
    [IO_FIELD_A_HYDRO] = {"a_hydro", "Accelerations", NULL, 3, EXP_ACCELERATION, EXP_NONE,
                          "Hydrodynamic accelerations of the particles"},
    [IO_FIELD_U_DT] = {"u_dt", "InternalEnergyRates", NULL, 1, EXP_POWER_PER_MASS, EXP_NONE,
                       "Time derivatives du/dt of the specific internal energies"},
    [IO_FIELD_H_DT] = {"h_dt", "SmoothingLengthRates", NULL, 1, EXP_VELOCITY, EXP_NONE,
                       "Time derivatives dh/dt of the smoothing lengths"},
    [IO_FIELD_V_SIG] = {"v_sig", "SignalVelocities", NULL, 1, EXP_VELOCITY, EXP_NONE,
                        "Maximal signal velocities of the particles"},
    [IO_FIELD_SOUNDSPEED] = {"soundspeed", "SoundSpeeds", NULL, 1, EXP_VELOCITY, EXP_NONE,
                             "Sound speeds c = sqrt(gamma P / rho) of the particles"},
    [IO_FIELD_RHO_DH] = {"rho_dh", "DensitySmoothingLengthDerivatives", NULL, 1,
                         {1, -4, 0, 0, 0}, EXP_NONE,
                         "Derivatives d rho / d h of the densities with respect to h"},
    [IO_FIELD_WCOUNT] = {"wcount", "WeightedNeighbourNumbers", NULL, 1, {0, -3, 0, 0, 0},
                         EXP_NONE, "Kernel number densities n = sum_j W(r_ij, h_i)"},
    [IO_FIELD_WCOUNT_DH] = {"wcount_dh", "WeightedNeighbourNumberDerivatives", NULL, 1,
                            {0, -4, 0, 0, 0}, EXP_NONE,
                            "Derivatives d n / d h of the kernel number densities"},
    [IO_FIELD_DIV_V] = {"div_v", "VelocityDivergences", NULL, 1, EXP_FREQUENCY, EXP_NONE,
                        "SPH velocity divergences of the particles"},
    [IO_FIELD_ROT_V] = {"rot_v", "VelocityCurls", NULL, 3, EXP_FREQUENCY, EXP_NONE,
                        "SPH velocity curls of the particles"},
    [IO_FIELD_F_GRADH] = {"f_gradh", "GradhTerms", NULL, 1, EXP_MASS, EXP_NONE,
                          "Grad-h terms f_i = phi_i (d rho_i / d h) / (1 + G_i), equations.md "
                          "section 3"},
    [IO_FIELD_BALSARA] = {"balsara", "BalsaraViscosities", NULL, 1, EXP_NONE, EXP_NONE,
                          "Balsara-weighted viscosity parameters alpha B_i"},
};

/** Names of the five `/Units` attributes and the cgs unit each stands for. */
static const char *const unit_attr_names[5] = {
    "Unit mass in cgs (U_M)",    "Unit length in cgs (U_L)",
    "Unit time in cgs (U_t)",    "Unit current in cgs (U_I)",
    "Unit temperature in cgs (U_T)",
};
static const char *const unit_exp_names[5] = {"U_M exponent", "U_L exponent",
                                              "U_t exponent", "U_I exponent",
                                              "U_T exponent"};
static const char *const unit_cgs_names[5] = {"g", "cm", "s", "A", "K"};

/** Number of particle types of a SWIFT header (NumPart_* arrays). */
#define IO_NTYPES 7

/* ------------------------------------------------------------------------- */
/* Table                                                                      */
/* ------------------------------------------------------------------------- */

void io_units_default(struct io_units *u) {
  u->mass = u->length = u->time = u->current = u->temperature = 1.0;
}

const struct io_field *io_field_table(size_t *count) {
  if (count) *count = IO_FIELD_COUNT;
  return io_fields;
}

void io_field_exponents(const struct io_field *f, double gamma, double out[5]) {
  for (int k = 0; k < 5; k++) out[k] = f->exponent[k] + gamma * f->gamma_exponent[k];
}

/** @brief The five units as an array in table order. */
static void units_array(const struct io_units *u, double out[5]) {
  out[0] = u->mass;
  out[1] = u->length;
  out[2] = u->time;
  out[3] = u->current;
  out[4] = u->temperature;
}

/* ------------------------------------------------------------------------- */
/* Messages                                                                   */
/* ------------------------------------------------------------------------- */

/** Where a message goes and which file it is about. */
struct io_ctx {
  const char *path; /*!< file the message names */
  char *errbuf;     /*!< message buffer (may be NULL) */
  size_t errlen;    /*!< its size */
};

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

/**
 * @brief Set the message "<path>: <text>" and return @p code.
 * @param h5 nonzero: append HDF5's description of the error on its stack
 */
static int io_fail(const struct io_ctx *c, int code, int h5, const char *fmt, ...) {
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

/**
 * @brief Format a value as the engine's and Python's messages do (error_fmt in error.c,
 * jaxsph/checks.py `fmt`): an integer below 1e16 without a fraction, otherwise the
 * shortest text that reads back to the same double ("0.1", "1e-05", "nan", "-inf").
 * @param buf at least 32 chars
 */
static const char *io_fmt(char *buf, double value) {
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

/** @brief Close an HDF5 identifier of any kind if it is valid, and invalidate it. */
static void h5_close(hid_t *id) {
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

/* ------------------------------------------------------------------------- */
/* Reading                                                                    */
/* ------------------------------------------------------------------------- */

/** @brief Printable name of an HDF5 type class. */
static const char *h5_class_name(H5T_class_t tc) {
  switch (tc) {
    case H5T_INTEGER: return "integer";
    case H5T_FLOAT: return "floating point";
    case H5T_STRING: return "string";
    case H5T_COMPOUND: return "compound";
    case H5T_ARRAY: return "array";
    case H5T_ENUM: return "enum";
    default: return "non-numeric";
  }
}

/**
 * @brief Read a numeric attribute of 1..max_n values (scalar or 1-D) into @p out.
 * @param where name of @p obj for messages ("/Header")
 * @param memtype memory type of @p out, which holds at least @p max_n elements
 * @param n_out receives the number of values, 0 if the attribute is missing
 * @param required nonzero: a missing attribute is an error
 */
static int read_attr(const struct io_ctx *c, hid_t obj, const char *where, const char *name,
                     hid_t memtype, void *out, size_t min_n, size_t max_n, size_t *n_out,
                     int required) {
  hid_t a = H5I_INVALID_HID, sp = H5I_INVALID_HID, ty = H5I_INVALID_HID;
  int rc = REFSPH_OK;
  *n_out = 0;
  htri_t ex = H5Aexists(obj, name);
  if (ex < 0) return io_fail(c, REFSPH_EIO, 1, "cannot read attribute %s of %s", name, where);
  if (ex == 0) {
    if (required) return io_fail(c, REFSPH_EINVAL, 0, "%s has no attribute %s", where, name);
    return REFSPH_OK;
  }
  if ((a = H5Aopen(obj, name, H5P_DEFAULT)) < 0 || (sp = H5Aget_space(a)) < 0 ||
      (ty = H5Aget_type(a)) < 0) {
    rc = io_fail(c, REFSPH_EIO, 1, "cannot open attribute %s of %s", name, where);
    goto done;
  }
  H5T_class_t tc = H5Tget_class(ty);
  if (tc != H5T_INTEGER && tc != H5T_FLOAT) {
    rc = io_fail(c, REFSPH_EINVAL, 0, "attribute %s of %s is %s, must be a number", name,
                 where, h5_class_name(tc));
    goto done;
  }
  int rank = H5Sget_simple_extent_ndims(sp);
  hssize_t np = H5Sget_simple_extent_npoints(sp);
  if (rank < 0 || np < 0) {
    rc = io_fail(c, REFSPH_EIO, 1, "cannot read the shape of attribute %s of %s", name, where);
    goto done;
  }
  if (rank > 1 || (size_t)np < min_n || (size_t)np > max_n) {
    if (min_n == max_n)
      rc = io_fail(c, REFSPH_EINVAL, 0,
                   "attribute %s of %s has %lld values (rank %d), must have %zu", name, where,
                   (long long)np, rank, min_n);
    else
      rc = io_fail(c, REFSPH_EINVAL, 0,
                   "attribute %s of %s has %lld values (rank %d), must have %zu to %zu", name,
                   where, (long long)np, rank, min_n, max_n);
    goto done;
  }
  if (H5Aread(a, memtype, out) < 0) {
    rc = io_fail(c, REFSPH_EIO, 1, "cannot read attribute %s of %s", name, where);
    goto done;
  }
  *n_out = (size_t)np;
done:
  h5_close(&ty);
  h5_close(&sp);
  h5_close(&a);
  return rc;
}

/** One `/PartType0` dataset the reader needs. */
struct ic_dataset {
  const char *names[2]; /*!< accepted names (singular IC name first), NULL-terminated */
  const char *field;    /*!< field name for messages */
  int components;       /*!< 1 or 3 */
  int is_id;            /*!< ParticleIDs: integer type required */
  hid_t dset;           /*!< open dataset, or invalid */
  const char *name;     /*!< the name found */
  hsize_t n;            /*!< its first dimension */
  int unsigned64;       /*!< integer type is unsigned and 64-bit (ParticleIDs) */
};

/** @brief Open the dataset of @p d in @p grp and check its rank, shape and type. */
static int open_ic_dataset(const struct io_ctx *c, hid_t grp, struct ic_dataset *d) {
  hid_t sp = H5I_INVALID_HID, ty = H5I_INVALID_HID;
  int rc = REFSPH_OK;
  for (int k = 0; k < 2 && d->names[k] != NULL; k++) {
    htri_t ex = H5Lexists(grp, d->names[k], H5P_DEFAULT);
    if (ex < 0) return io_fail(c, REFSPH_EIO, 1, "cannot look up /PartType0/%s", d->names[k]);
    if (ex > 0) {
      d->name = d->names[k];
      break;
    }
  }
  if (d->name == NULL) {
    if (d->names[1] != NULL)
      return io_fail(c, REFSPH_EINVAL, 0, "/PartType0 has no dataset %s (or %s)", d->names[0],
                     d->names[1]);
    return io_fail(c, REFSPH_EINVAL, 0, "/PartType0 has no dataset %s", d->names[0]);
  }
  if ((d->dset = H5Dopen2(grp, d->name, H5P_DEFAULT)) < 0)
    return io_fail(c, REFSPH_EINVAL, 1, "cannot open /PartType0/%s as a dataset", d->name);
  if ((sp = H5Dget_space(d->dset)) < 0 || (ty = H5Dget_type(d->dset)) < 0) {
    rc = io_fail(c, REFSPH_EIO, 1, "cannot read the shape of /PartType0/%s", d->name);
    goto done;
  }
  H5T_class_t tc = H5Tget_class(ty);
  if (d->is_id ? tc != H5T_INTEGER : tc != H5T_FLOAT) {
    rc = io_fail(c, REFSPH_EINVAL, 0, "/PartType0/%s is %s, must be %s", d->name,
                 h5_class_name(tc), d->is_id ? "integer" : "floating point");
    goto done;
  }
  if (d->is_id) d->unsigned64 = H5Tget_sign(ty) == H5T_SGN_NONE && H5Tget_size(ty) >= 8;
  int rank = H5Sget_simple_extent_ndims(sp);
  hsize_t dims[H5S_MAX_RANK] = {0};
  if (rank < 0 || H5Sget_simple_extent_dims(sp, dims, NULL) < 0) {
    rc = io_fail(c, REFSPH_EIO, 1, "cannot read the shape of /PartType0/%s", d->name);
    goto done;
  }
  int ok = d->components == 1 ? rank == 1 : (rank == 2 && dims[1] == 3);
  if (!ok) {
    char shape[96] = "()";
    if (rank == 1) snprintf(shape, sizeof shape, "(%llu)", (unsigned long long)dims[0]);
    if (rank >= 2)
      snprintf(shape, sizeof shape, "(%llu, %llu%s)", (unsigned long long)dims[0],
               (unsigned long long)dims[1], rank > 2 ? ", ..." : "");
    rc = io_fail(c, REFSPH_EINVAL, 0, "/PartType0/%s has shape %s, must be %s", d->name,
                 shape, d->components == 1 ? "(N)" : "(N, 3)");
    goto done;
  }
  d->n = dims[0];
done:
  h5_close(&ty);
  h5_close(&sp);
  return rc;
}

/** @brief Read dataset @p d (checked by open_ic_dataset) as doubles into a new array. */
static int read_ic_doubles(const struct io_ctx *c, const struct ic_dataset *d, size_t n,
                           double **out) {
  size_t count = n * (size_t)d->components;
  if ((*out = malloc(count * sizeof **out)) == NULL)
    return io_fail(c, REFSPH_ENOMEM, 0, "out of memory reading /PartType0/%s (%zu values)",
                   d->name, count);
  if (H5Dread(d->dset, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, *out) < 0)
    return io_fail(c, REFSPH_EIO, 1, "cannot read /PartType0/%s", d->name);
  return REFSPH_OK;
}

/** @brief Read the ParticleIDs dataset as int64 (unsigned 64-bit values checked). */
static int read_ic_ids(const struct io_ctx *c, const struct ic_dataset *d, size_t n,
                       int64_t **out) {
  if ((*out = malloc(n * sizeof **out)) == NULL)
    return io_fail(c, REFSPH_ENOMEM, 0, "out of memory reading /PartType0/%s", d->name);
  hid_t mem = d->unsigned64 ? H5T_NATIVE_UINT64 : H5T_NATIVE_INT64;
  if (H5Dread(d->dset, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, *out) < 0)
    return io_fail(c, REFSPH_EIO, 1, "cannot read /PartType0/%s", d->name);
  if (d->unsigned64) {
    const uint64_t *raw = (const uint64_t *)*out;
    for (size_t i = 0; i < n; i++)
      if (raw[i] > (uint64_t)INT64_MAX)
        return io_fail(c, REFSPH_EINVAL, 0,
                       "/PartType0/%s row %zu is %llu, must be at most 2^63 - 1", d->name, i,
                       (unsigned long long)raw[i]);
  }
  return REFSPH_OK;
}

/** @brief Order of int64 values for qsort. */
static int cmp_int64(const void *a, const void *b) {
  int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
  return (x > y) - (x < y);
}

/** @brief Check that the ids are unique; names a repeated id. */
static int check_unique_ids(const struct io_ctx *c, const int64_t *id, size_t n,
                            const char *dataset) {
  int64_t *s = malloc(n * sizeof *s);
  if (s == NULL) return io_fail(c, REFSPH_ENOMEM, 0, "out of memory checking ids");
  memcpy(s, id, n * sizeof *s);
  qsort(s, n, sizeof *s, cmp_int64);
  int rc = REFSPH_OK;
  for (size_t i = 1; i < n; i++)
    if (s[i] == s[i - 1]) {
      rc = io_fail(c, REFSPH_EINVAL, 0, "id %lld is used by more than one particle (/PartType0/%s)",
                   (long long)s[i], dataset);
      break;
    }
  free(s);
  return rc;
}

/**
 * @brief Check one field's values: finite, within range, zero beyond @p dim.
 * @param range 0 none, 1 "> 0", 2 ">= 0"
 */
static int check_values(const struct io_ctx *c, const struct ic_dataset *d, const double *a,
                        const int64_t *id, size_t n, int dim, int range) {
  const int nc = d->components;
  for (size_t i = 0; i < n; i++)
    for (int k = 0; k < nc; k++) {
      double val = a[i * nc + k];
      char name[32];
      if (nc == 1)
        snprintf(name, sizeof name, "%s", d->field);
      else
        snprintf(name, sizeof name, "%s[%d]", d->field, k);
      const char *bad = !isfinite(val)              ? "finite"
                        : range == 1 && !(val > 0)  ? "> 0"
                        : range == 2 && !(val >= 0) ? ">= 0"
                                                    : NULL;
      char vb[32];
      if (bad != NULL)
        return io_fail(c, REFSPH_EINVAL, 0, "%s of particle %lld is %s, must be %s (/PartType0/%s)",
                       name, (long long)id[i], io_fmt(vb, val), bad, d->name);
      if (nc == 3 && k >= dim && val != 0)
        return io_fail(c, REFSPH_EINVAL, 0,
                       "%s of particle %lld is %s, but Dimension is %d: components beyond the "
                       "dimension must be 0 (/PartType0/%s)",
                       name, (long long)id[i], io_fmt(vb, val), dim, d->name);
    }
  return REFSPH_OK;
}

/** @brief Read and check the `/Header` attributes into @p ics; @p total gets N. */
static int read_header(const struct io_ctx *c, hid_t file, struct io_ics *ics,
                       long long *total) {
  hid_t hdr = H5I_INVALID_HID;
  int rc = REFSPH_OK;
  size_t cnt;
  htri_t ex = H5Lexists(file, "Header", H5P_DEFAULT);
  if (ex < 0) return io_fail(c, REFSPH_EIO, 1, "cannot look up /Header");
  if (ex == 0) return io_fail(c, REFSPH_EINVAL, 0, "no /Header group");
  if ((hdr = H5Gopen2(file, "Header", H5P_DEFAULT)) < 0)
    return io_fail(c, REFSPH_EINVAL, 1, "cannot open /Header as a group");

  double box[3];
  if ((rc = read_attr(c, hdr, "/Header", "BoxSize", H5T_NATIVE_DOUBLE, box, 1, 3, &cnt, 1)))
    goto done;
  if (cnt == 2) {
    rc = io_fail(c, REFSPH_EINVAL, 0,
                 "attribute BoxSize of /Header has 2 values, must have 1 or 3");
    goto done;
  }
  for (int k = 0; k < 3; k++) {
    ics->box[k] = cnt == 1 ? box[0] : box[k];
    if (!(isfinite(ics->box[k]) && ics->box[k] > 0)) {
      char vb[32];
      rc = io_fail(c, REFSPH_EINVAL, 0, "BoxSize[%d] of /Header is %s, must be finite and > 0",
                   cnt == 1 ? 0 : k, io_fmt(vb, ics->box[k]));
      goto done;
    }
  }

  int dim = 3;
  if ((rc = read_attr(c, hdr, "/Header", "Dimension", H5T_NATIVE_INT, &dim, 1, 1, &cnt, 0)))
    goto done;
  if (dim < 1 || dim > 3) {
    rc = io_fail(c, REFSPH_EINVAL, 0, "Dimension of /Header is %d, must be 1, 2 or 3", dim);
    goto done;
  }
  ics->dim = dim;

  long long tot[IO_NTYPES] = {0}, high[IO_NTYPES] = {0}, this_file[IO_NTYPES] = {0};
  size_t ntot, nhigh, nthis;
  if ((rc = read_attr(c, hdr, "/Header", "NumPart_Total", H5T_NATIVE_LLONG, tot, 6, 7, &ntot, 1)) ||
      (rc = read_attr(c, hdr, "/Header", "NumPart_Total_HighWord", H5T_NATIVE_LLONG, high, 1, 7,
                      &nhigh, 0)) ||
      (rc = read_attr(c, hdr, "/Header", "NumPart_ThisFile", H5T_NATIVE_LLONG, this_file, 6, 7,
                      &nthis, 0)))
    goto done;
  for (size_t k = 0; k < ntot; k++) {
    if (tot[k] < 0 || tot[k] > (1LL << 53) || high[k] < 0 || high[k] > (1LL << 20)) {
      rc = io_fail(c, REFSPH_EINVAL, 0,
                   "NumPart_Total[%zu] of /Header is %lld (high word %lld), out of range", k,
                   tot[k], high[k]);
      goto done;
    }
    if (k > 0 && (tot[k] != 0 || high[k] != 0)) {
      rc = io_fail(c, REFSPH_EINVAL, 0,
                   "NumPart_Total[%zu] of /Header is %lld: only gas particles (PartType0) are "
                   "supported",
                   k, tot[k]);
      goto done;
    }
  }
  *total = tot[0] + (high[0] << 32);
  if (nthis > 0 && this_file[0] != *total) {
    rc = io_fail(c, REFSPH_EINVAL, 0,
                 "NumPart_ThisFile[0] of /Header is %lld but NumPart_Total[0] is %lld: only "
                 "single-file initial conditions are supported",
                 this_file[0], *total);
    goto done;
  }

  int nfiles = 1;
  if ((rc = read_attr(c, hdr, "/Header", "NumFilesPerSnapshot", H5T_NATIVE_INT, &nfiles, 1, 1,
                      &cnt, 0)))
    goto done;
  if (nfiles != 1) {
    rc = io_fail(c, REFSPH_EINVAL, 0,
                 "NumFilesPerSnapshot of /Header is %d: only single-file initial conditions "
                 "are supported",
                 nfiles);
    goto done;
  }

  long long flag[IO_NTYPES] = {0};
  if ((rc = read_attr(c, hdr, "/Header", "Flag_Entropy_ICs", H5T_NATIVE_LLONG, flag, 1, 7, &cnt,
                      0)))
    goto done;
  if (flag[0] != 0) {
    rc = io_fail(c, REFSPH_EINVAL, 0,
                 "Flag_Entropy_ICs of /Header is %lld: entropy initial conditions are not "
                 "supported; give InternalEnergy and set Flag_Entropy_ICs to 0",
                 flag[0]);
    goto done;
  }

  double t = 0;
  if ((rc = read_attr(c, hdr, "/Header", "Time", H5T_NATIVE_DOUBLE, &t, 1, 1, &cnt, 0)))
    goto done;
  if (cnt > 0 && !isfinite(t)) {
    char vb[32];
    rc = io_fail(c, REFSPH_EINVAL, 0, "Time of /Header is %s, must be finite", io_fmt(vb, t));
    goto done;
  }
  ics->has_time = cnt > 0;
  ics->time = t;
done:
  h5_close(&hdr);
  return rc;
}

/** @brief Read the optional `/Units` group (all five attributes, each > 0). */
static int read_units(const struct io_ctx *c, hid_t file, struct io_ics *ics) {
  io_units_default(&ics->units);
  htri_t ex = H5Lexists(file, "Units", H5P_DEFAULT);
  if (ex < 0) return io_fail(c, REFSPH_EIO, 1, "cannot look up /Units");
  if (ex == 0) return REFSPH_OK;
  hid_t g = H5Gopen2(file, "Units", H5P_DEFAULT);
  if (g < 0) return io_fail(c, REFSPH_EINVAL, 1, "cannot open /Units as a group");
  double val[5];
  int rc = REFSPH_OK;
  for (int k = 0; k < 5 && rc == REFSPH_OK; k++) {
    size_t cnt;
    rc = read_attr(c, g, "/Units", unit_attr_names[k], H5T_NATIVE_DOUBLE, &val[k], 1, 1, &cnt, 1);
    char vb[32];
    if (rc == REFSPH_OK && !(isfinite(val[k]) && val[k] > 0))
      rc = io_fail(c, REFSPH_EINVAL, 0, "%s of /Units is %s, must be finite and > 0",
                   unit_attr_names[k], io_fmt(vb, val[k]));
  }
  H5Gclose(g);
  if (rc) return rc;
  ics->units = (struct io_units){val[0], val[1], val[2], val[3], val[4]};
  ics->has_units = 1;
  return REFSPH_OK;
}

void io_ics_clean(struct io_ics *ics) {
  if (ics == NULL) return;
  free(ics->id);
  free(ics->x);
  free(ics->v);
  free(ics->m);
  free(ics->h);
  free(ics->u);
  memset(ics, 0, sizeof *ics);
}

/** Order of the datasets of struct ic_dataset in io_read_ics. */
enum { DS_ID, DS_X, DS_V, DS_M, DS_H, DS_U, DS_COUNT };

int io_read_ics(const char *path, struct io_ics *ics, char *errbuf, size_t errlen) {
  const struct io_ctx c = {path != NULL ? path : "(null)", errbuf, errlen};
  hid_t file = H5I_INVALID_HID, grp = H5I_INVALID_HID;
  /* The six IC rows of the names table; the snapshot name is accepted too. */
  static const int rows[DS_COUNT] = {[DS_ID] = IO_FIELD_ID, [DS_X] = IO_FIELD_X,
                                     [DS_V] = IO_FIELD_V,   [DS_M] = IO_FIELD_M,
                                     [DS_H] = IO_FIELD_H,   [DS_U] = IO_FIELD_U};
  struct ic_dataset ds[DS_COUNT];
  for (int k = 0; k < DS_COUNT; k++) {
    const struct io_field *f = &io_fields[rows[k]];
    const int plural = strcmp(f->ic_dataset, f->dataset) != 0;
    ds[k] = (struct ic_dataset){{f->ic_dataset, plural ? f->dataset : NULL},
                                f->field, f->components, k == DS_ID, H5I_INVALID_HID,
                                NULL, 0, 0};
  }
  int rc = REFSPH_OK;
  if (errbuf != NULL && errlen > 0) errbuf[0] = '\0';
  if (ics == NULL || path == NULL) return io_fail(&c, REFSPH_EINVAL, 0, "no file or output given");
  memset(ics, 0, sizeof *ics);
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL);

  /* Give the system's reason for a missing or unreadable file, not HDF5's. */
  struct stat st;
  if (stat(path, &st) != 0) return io_fail(&c, REFSPH_EIO, 0, "cannot open: %s", strerror(errno));
  if (S_ISDIR(st.st_mode)) return io_fail(&c, REFSPH_EIO, 0, "is a directory, not an HDF5 file");
  FILE *probe = fopen(path, "rb");
  if (probe == NULL) return io_fail(&c, REFSPH_EIO, 0, "cannot open: %s", strerror(errno));
  fclose(probe);
#if H5_VERSION_GE(1, 12, 0)
  htri_t is_h5 = H5Fis_accessible(path, H5P_DEFAULT);
#else
  htri_t is_h5 = H5Fis_hdf5(path);
#endif
  if (is_h5 <= 0) return io_fail(&c, REFSPH_EIO, is_h5 < 0, "not an HDF5 file");
  if ((file = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT)) < 0)
    return io_fail(&c, REFSPH_EIO, 1, "cannot open the HDF5 file (truncated or corrupted?)");

  long long total = 0;
  if ((rc = read_header(&c, file, ics, &total)) || (rc = read_units(&c, file, ics))) goto done;
  if (total == 0) {
    rc = io_fail(&c, REFSPH_EINVAL, 0, "no gas particles: NumPart_Total[0] of /Header is 0");
    goto done;
  }

  htri_t ex = H5Lexists(file, "PartType0", H5P_DEFAULT);
  if (ex < 0) {
    rc = io_fail(&c, REFSPH_EIO, 1, "cannot look up /PartType0");
    goto done;
  }
  if (ex == 0) {
    rc = io_fail(&c, REFSPH_EINVAL, 0, "no /PartType0 group");
    goto done;
  }
  if ((grp = H5Gopen2(file, "PartType0", H5P_DEFAULT)) < 0) {
    rc = io_fail(&c, REFSPH_EINVAL, 1, "cannot open /PartType0 as a group");
    goto done;
  }
  for (int k = 0; k < DS_COUNT; k++)
    if ((rc = open_ic_dataset(&c, grp, &ds[k]))) goto done;
  /* Every length must agree before anything is allocated. */
  for (int k = 0; k < DS_COUNT; k++)
    if (ds[k].n != (hsize_t)total) {
      rc = io_fail(&c, REFSPH_EINVAL, 0,
                   "/PartType0/%s has %llu rows but NumPart_Total[0] of /Header is %lld",
                   ds[k].name, (unsigned long long)ds[k].n, total);
      goto done;
    }
  const size_t n = (size_t)total;
  if ((rc = read_ic_ids(&c, &ds[DS_ID], n, &ics->id)) ||
      (rc = read_ic_doubles(&c, &ds[DS_X], n, &ics->x)) ||
      (rc = read_ic_doubles(&c, &ds[DS_V], n, &ics->v)) ||
      (rc = read_ic_doubles(&c, &ds[DS_M], n, &ics->m)) ||
      (rc = read_ic_doubles(&c, &ds[DS_H], n, &ics->h)) ||
      (rc = read_ic_doubles(&c, &ds[DS_U], n, &ics->u)))
    goto done;
  ics->n = n;

  if ((rc = check_unique_ids(&c, ics->id, n, ds[DS_ID].name)) ||
      (rc = check_values(&c, &ds[DS_X], ics->x, ics->id, n, ics->dim, 0)) ||
      (rc = check_values(&c, &ds[DS_V], ics->v, ics->id, n, ics->dim, 0)) ||
      (rc = check_values(&c, &ds[DS_M], ics->m, ics->id, n, ics->dim, 1)) ||
      (rc = check_values(&c, &ds[DS_H], ics->h, ics->id, n, ics->dim, 1)) ||
      (rc = check_values(&c, &ds[DS_U], ics->u, ics->id, n, ics->dim, 2)))
    goto done;

done:
  for (int k = 0; k < DS_COUNT; k++) h5_close(&ds[k].dset);
  h5_close(&grp);
  if (file >= 0 && H5Fclose(file) < 0 && rc == REFSPH_OK)
    rc = io_fail(&c, REFSPH_EIO, 1, "cannot close the file");
  H5Eclear2(H5E_DEFAULT);
  if (rc != REFSPH_OK) io_ics_clean(ics);
  return rc;
}

/* ------------------------------------------------------------------------- */
/* Writing                                                                    */
/* ------------------------------------------------------------------------- */

/** What the snapshot writer keeps while the file is open. */
struct io_writer {
  struct io_ctx c; /*!< message target (names the final file) */
  hid_t dcpl;      /*!< dataset creation properties: no time stamps */
  hid_t gcpl;      /*!< group creation properties: no time stamps */
};

/** @brief Write a 1-D numeric attribute of @p n values. */
static int write_attr(const struct io_writer *w, hid_t loc, const char *where, const char *name,
                      hid_t filetype, hid_t memtype, size_t n, const void *data) {
  hsize_t dims[1] = {n};
  hid_t sp = H5Screate_simple(1, dims, NULL);
  hid_t a = sp < 0 ? H5I_INVALID_HID
                   : H5Acreate2(loc, name, filetype, sp, H5P_DEFAULT, H5P_DEFAULT);
  int rc = REFSPH_OK;
  if (a < 0 || H5Awrite(a, memtype, data) < 0)
    rc = io_fail(&w->c, REFSPH_EIO, 1, "cannot write attribute %s of %s", name, where);
  h5_close(&a);
  h5_close(&sp);
  return rc;
}

/** @brief Write doubles as a 1-D attribute. */
static int write_attr_d(const struct io_writer *w, hid_t loc, const char *where,
                        const char *name, size_t n, const double *v) {
  return write_attr(w, loc, where, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, n, v);
}

/** @brief Write one double as a 1-element attribute. */
static int write_attr_1d(const struct io_writer *w, hid_t loc, const char *where,
                         const char *name, double v) {
  return write_attr_d(w, loc, where, name, 1, &v);
}

/** @brief Write one int as a 1-element 32-bit attribute. */
static int write_attr_1i(const struct io_writer *w, hid_t loc, const char *where,
                         const char *name, int v) {
  return write_attr(w, loc, where, name, H5T_STD_I32LE, H5T_NATIVE_INT, 1, &v);
}

/** @brief Write a fixed-length string attribute, as SWIFT does. */
static int write_attr_s(const struct io_writer *w, hid_t loc, const char *where,
                        const char *name, const char *s) {
  hid_t ty = H5Tcopy(H5T_C_S1), sp = H5I_INVALID_HID, a = H5I_INVALID_HID;
  int rc = REFSPH_OK;
  size_t len = strlen(s);
  if (ty < 0 || H5Tset_size(ty, len > 0 ? len : 1) < 0 || (sp = H5Screate(H5S_SCALAR)) < 0 ||
      (a = H5Acreate2(loc, name, ty, sp, H5P_DEFAULT, H5P_DEFAULT)) < 0 ||
      H5Awrite(a, ty, len > 0 ? s : " ") < 0)
    rc = io_fail(&w->c, REFSPH_EIO, 1, "cannot write attribute %s of %s", name, where);
  h5_close(&a);
  h5_close(&sp);
  h5_close(&ty);
  return rc;
}

/** @brief Create group @p name in @p file (no time stamps). */
static int create_group(const struct io_writer *w, hid_t file, const char *name, hid_t *out) {
  if ((*out = H5Gcreate2(file, name, H5P_DEFAULT, w->gcpl, H5P_DEFAULT)) < 0)
    return io_fail(&w->c, REFSPH_EIO, 1, "cannot create group %s", name);
  return REFSPH_OK;
}

/** @brief Printed kernel name (HydroScheme "Kernel function"). */
static const char *kernel_name(int kernel) {
  return kernel == REFSPH_KERNEL_WENDLAND_C2 ? "Wendland C2" : "Cubic spline (M4)";
}

/** @brief Kernel support ratio gamma_K (equations.md §1). */
static double kernel_gamma(int kernel, int dim) {
  const double cubic[3] = {sqrt(3.0), sqrt(98.0 / 31.0), sqrt(10.0 / 3.0)};
  const double wendland[3] = {sqrt(21.0 / 8.0), sqrt(18.0 / 5.0), sqrt(15.0 / 4.0)};
  int d = dim >= 1 && dim <= 3 ? dim - 1 : 2;
  return kernel == REFSPH_KERNEL_WENDLAND_C2 ? wendland[d] : cubic[d];
}

/** @brief Write `/Header`. */
static int write_header(const struct io_writer *w, hid_t file, const struct io_snapshot *s) {
  hid_t g;
  int rc = create_group(w, file, "Header", &g);
  if (rc) return rc;
  const char *at = "/Header";
  long long this_file[IO_NTYPES] = {(long long)s->n};
  unsigned low[IO_NTYPES] = {(unsigned)(s->n & 0xffffffffu)};
  unsigned high[IO_NTYPES] = {(unsigned)((unsigned long long)s->n >> 32)};
  unsigned zeros_u[IO_NTYPES] = {0};
  int has_type[IO_NTYPES] = {1};
  double zeros_d[IO_NTYPES] = {0}, shift[3] = {0};
  if ((rc = write_attr_d(w, g, at, "BoxSize", 3, s->params.box)) ||
      (rc = write_attr_1d(w, g, at, "Time", s->time)) ||
      (rc = write_attr_1i(w, g, at, "Dimension", s->params.dim)) ||
      (rc = write_attr_1d(w, g, at, "Redshift", 0.0)) ||
      (rc = write_attr_1d(w, g, at, "Scale-factor", 1.0)) ||
      (rc = write_attr_s(w, g, at, "Code", "refsph")) ||
      (rc = write_attr_s(w, g, at, "RunName", "refsph")) ||
      (rc = write_attr_d(w, g, at, "Shift", 3, shift)) ||
      (rc = write_attr_1i(w, g, at, "NumPartTypes", IO_NTYPES)) ||
      (rc = write_attr(w, g, at, "NumPart_ThisFile", H5T_STD_I64LE, H5T_NATIVE_LLONG, IO_NTYPES,
                       this_file)) ||
      (rc = write_attr(w, g, at, "NumPart_Total", H5T_STD_U32LE, H5T_NATIVE_UINT, IO_NTYPES,
                       low)) ||
      (rc = write_attr(w, g, at, "NumPart_Total_HighWord", H5T_STD_U32LE, H5T_NATIVE_UINT,
                       IO_NTYPES, high)) ||
      (rc = write_attr(w, g, at, "TotalNumberOfParticles", H5T_STD_I64LE, H5T_NATIVE_LLONG,
                       IO_NTYPES, this_file)) ||
      (rc = write_attr_d(w, g, at, "MassTable", IO_NTYPES, zeros_d)) ||
      (rc = write_attr_d(w, g, at, "InitialMassTable", IO_NTYPES, zeros_d)) ||
      (rc = write_attr(w, g, at, "Flag_Entropy_ICs", H5T_STD_U32LE, H5T_NATIVE_UINT, IO_NTYPES,
                       zeros_u)) ||
      (rc = write_attr_1i(w, g, at, "NumFilesPerSnapshot", 1)) ||
      (rc = write_attr_1i(w, g, at, "ThisFile", 0)) ||
      (rc = write_attr_1i(w, g, at, "Virtual", 0)) ||
      (rc = write_attr(w, g, at, "CanHaveTypes", H5T_STD_I32LE, H5T_NATIVE_INT, IO_NTYPES,
                       has_type)) ||
      (rc = write_attr_s(w, g, at, "OutputType", "FullVolume")) ||
      (rc = write_attr_1d(w, g, at, "TimeStep", s->dt)) ||
      (rc = write_attr_1i(w, g, at, "ErrorCode", s->error_code)))
    goto done;
done:
  H5Gclose(g);
  return rc;
}

/** @brief Write a units group (`/Units` or `/InternalCodeUnits`). */
static int write_units(const struct io_writer *w, hid_t file, const char *name,
                       const struct io_units *u) {
  hid_t g;
  int rc = create_group(w, file, name, &g);
  if (rc) return rc;
  double val[5];
  units_array(u, val);
  for (int k = 0; k < 5 && rc == REFSPH_OK; k++)
    rc = write_attr_1d(w, g, name, unit_attr_names[k], val[k]);
  H5Gclose(g);
  return rc;
}

/** @brief Write `/Cosmology`, `/HydroScheme` and `/Parameters`. */
static int write_scheme(const struct io_writer *w, hid_t file, const struct io_snapshot *s) {
  const struct refsph_params *p = &s->params;
  hid_t g;
  int rc = create_group(w, file, "Cosmology", &g);
  if (rc) return rc;
  rc = write_attr_1i(w, g, "/Cosmology", "Cosmological run", 0);
  H5Gclose(g);
  if (rc || (rc = create_group(w, file, "HydroScheme", &g))) return rc;
  const char *at = "/HydroScheme";
  const double gk = kernel_gamma(p->kernel, p->dim);
  const double pi = 3.14159265358979323846;
  const double vd = p->dim == 1 ? 2.0 : p->dim == 2 ? pi : 4.0 * pi / 3.0;
  const double n_ngb = vd * pow(gk * p->eta, p->dim);
  if ((rc = write_attr_s(w, g, at, "Scheme", "Minimal version of SPH (e.g. Price 2010)")) ||
      (rc = write_attr_s(w, g, at, "Kernel function", kernel_name(p->kernel))) ||
      (rc = write_attr_s(w, g, at, "Equation of state", "Ideal gas")) ||
      (rc = write_attr_s(w, g, at, "Viscosity Model",
                         "Minimal treatment as in Monaghan (1992), Balsara switch")) ||
      (rc = write_attr_1d(w, g, at, "Adiabatic index", p->gamma)) ||
      (rc = write_attr_1i(w, g, at, "Dimension", p->dim)) ||
      (rc = write_attr_1d(w, g, at, "Kernel eta", p->eta)) ||
      (rc = write_attr_1d(w, g, at, "Kernel gamma", gk)) ||
      (rc = write_attr_1d(w, g, at, "Kernel target N_ngb", n_ngb)) ||
      (rc = write_attr_1d(w, g, at, "Smoothing length tolerance", p->h_tolerance)) ||
      (rc = write_attr_1d(w, g, at, "Maximal smoothing length [internal units]", p->h_max)) ||
      (rc = write_attr_1d(w, g, at, "Minimal smoothing length [internal units]", p->h_min)) ||
      (rc = write_attr_1i(w, g, at, "Max ghost iterations", p->max_h_iterations)) ||
      (rc = write_attr_1d(w, g, at, "CFL parameter", p->cfl)) ||
      (rc = write_attr_1d(w, g, at, "Volume max change time-step", p->max_volume_change)) ||
      (rc = write_attr_1d(w, g, at, "Volume log(max(delta h))", log(p->max_volume_change))) ||
      (rc = write_attr_1d(w, g, at, "Alpha viscosity", p->alpha)) ||
      (rc = write_attr_1d(w, g, at, "Beta viscosity", 3.0)))
    goto done;
done:
  H5Gclose(g);
  if (rc || (rc = create_group(w, file, "Parameters", &g))) return rc;
  for (size_t k = 0; k < s->nparameters && rc == REFSPH_OK; k++) {
    const struct io_param *q = &s->parameters[k];
    if (q->type == IO_PARAM_STRING)
      rc = write_attr_s(w, g, "/Parameters", q->name, q->text);
    else if (q->type == IO_PARAM_DOUBLE)
      rc = write_attr_d(w, g, "/Parameters", q->name, (size_t)q->count, q->d);
    else
      rc = write_attr(w, g, "/Parameters", q->name, H5T_STD_I64LE, H5T_NATIVE_INT64,
                      (size_t)q->count, q->i);
  }
  H5Gclose(g);
  return rc;
}

/** @brief "<factor> [ g cm^-3 ]" ("[ - ]" when dimensionless), as jaxsph/io.py writes it. */
static void cgs_expression(double factor, const double e[5], char *buf, size_t len) {
  int used = snprintf(buf, len, "%.5e [", factor);
  int any = 0;
  for (int k = 0; k < 5 && used >= 0 && (size_t)used < len; k++) {
    if (e[k] == 0) continue;
    any = 1;
    if (e[k] == 1)
      used += snprintf(buf + used, len - (size_t)used, " %s", unit_cgs_names[k]);
    else
      used += snprintf(buf + used, len - (size_t)used, " %s^%g", unit_cgs_names[k], e[k]);
  }
  if (used >= 0 && (size_t)used < len)
    snprintf(buf + used, len - (size_t)used, "%s ]", any ? "" : " -");
}

/** @brief Write the per-dataset attributes swiftsimio and SWIFT tools read. */
static int write_field_attrs(const struct io_writer *w, hid_t d, const char *where,
                             const struct io_field *f, const struct io_snapshot *s) {
  double e[5], units[5], factor = 1.0;
  char expr[96];
  int rc = REFSPH_OK;
  io_field_exponents(f, s->params.gamma, e);
  units_array(&s->units, units);
  for (int k = 0; k < 5; k++)
    if (e[k] != 0) factor *= pow(units[k], e[k]);
  cgs_expression(factor, e, expr, sizeof expr);
  for (int k = 0; k < 5 && rc == REFSPH_OK; k++)
    rc = write_attr_1d(w, d, where, unit_exp_names[k], e[k]);
  if (rc || (rc = write_attr_1d(w, d, where, "a-scale exponent", 0.0)) ||
      (rc = write_attr_1d(w, d, where, "h-scale exponent", 0.0)) ||
      (rc = write_attr_s(w, d, where, "Description", f->description)) ||
      (rc = write_attr_s(w, d, where, "Expression for physical CGS units", expr)) ||
      (rc = write_attr_s(w, d, where, "Lossy compression filter", "None")) ||
      (rc = write_attr_1i(w, d, where, "Value stored as physical", 0)) ||
      (rc = write_attr_1i(w, d, where, "Property can be converted to comoving", 1)) ||
      (rc = write_attr_1d(w, d, where,
                          "Conversion factor to CGS (not including cosmological corrections)",
                          factor)) ||
      (rc = write_attr_1d(w, d, where,
                          "Conversion factor to physical CGS (including cosmological "
                          "corrections)",
                          factor)))
    return rc;
  return REFSPH_OK;
}

/** @brief Write one `/PartType0` dataset with its attributes. */
static int write_field(const struct io_writer *w, hid_t grp, const struct io_field *f,
                       const struct io_snapshot *s, const void *data, int is_id) {
  char where[96];
  snprintf(where, sizeof where, "/PartType0/%s", f->dataset);
  hsize_t dims[2] = {s->n, 3};
  hid_t filetype = H5T_IEEE_F64LE, memtype = H5T_NATIVE_DOUBLE;
  if (is_id) {
    int negative = 0;
    for (size_t i = 0; i < s->n; i++) negative |= s->id[i] < 0;
    filetype = negative ? H5T_STD_I64LE : H5T_STD_U64LE; /* SWIFT's ids are unsigned */
    memtype = H5T_NATIVE_INT64;
  }
  hid_t sp = H5Screate_simple(f->components == 3 ? 2 : 1, dims, NULL);
  hid_t d = sp < 0 ? H5I_INVALID_HID
                   : H5Dcreate2(grp, f->dataset, filetype, sp, H5P_DEFAULT, w->dcpl, H5P_DEFAULT);
  int rc = REFSPH_OK;
  if (d < 0 || H5Dwrite(d, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
    rc = io_fail(&w->c, REFSPH_EIO, 1, "cannot write dataset %s", where);
  if (rc == REFSPH_OK) rc = write_field_attrs(w, d, where, f, s);
  h5_close(&d);
  h5_close(&sp);
  return rc;
}

/** @brief Write `/PartType0` (and the SWIFT alias `/GasParticles`). */
static int write_particles(const struct io_writer *w, hid_t file, const struct io_snapshot *s) {
  double *entropy = NULL;
  const double *a_ent = s->field[IO_FIELD_ENTROPY];
  if (a_ent == NULL) {
    if ((entropy = malloc(s->n * sizeof *entropy)) == NULL)
      return io_fail(&w->c, REFSPH_ENOMEM, 0, "out of memory computing entropies");
    const double g = s->params.gamma;
    const double *rho = s->field[IO_FIELD_RHO], *u = s->field[IO_FIELD_U];
    for (size_t i = 0; i < s->n; i++)
      entropy[i] = rho[i] > 0 ? (g - 1.0) * u[i] * pow(rho[i], 1.0 - g) : 0.0;
    a_ent = entropy;
  }
  hid_t g;
  int rc = create_group(w, file, "PartType0", &g);
  for (int k = 0; k < IO_FIELD_COUNT && rc == REFSPH_OK; k++) {
    const void *data = k == IO_FIELD_ID ? (const void *)s->id
                       : k == IO_FIELD_ENTROPY ? (const void *)a_ent
                                               : (const void *)s->field[k];
    rc = write_field(w, g, &io_fields[k], s, data, k == IO_FIELD_ID);
  }
  h5_close(&g);
  if (rc == REFSPH_OK && H5Lcreate_soft("/PartType0", file, "GasParticles", H5P_DEFAULT,
                                        H5P_DEFAULT) < 0)
    rc = io_fail(&w->c, REFSPH_EIO, 1, "cannot create the link /GasParticles");
  free(entropy);
  return rc;
}

/** @brief Check a snapshot description before any file is created. */
static int check_snapshot(const struct io_ctx *c, const struct io_snapshot *s) {
  if (s == NULL) return io_fail(c, REFSPH_EINVAL, 0, "no snapshot given");
  if (s->n == 0) return io_fail(c, REFSPH_EINVAL, 0, "snapshot has no particles (N = 0)");
  if (s->params.dim < 1 || s->params.dim > 3)
    return io_fail(c, REFSPH_EINVAL, 0, "snapshot dim is %d, must be 1, 2 or 3", s->params.dim);
  if (s->id == NULL) return io_fail(c, REFSPH_EINVAL, 0, "snapshot field id is missing");
  for (int k = 0; k < IO_FIELD_COUNT; k++)
    if (k != IO_FIELD_ID && k != IO_FIELD_ENTROPY && s->field[k] == NULL)
      return io_fail(c, REFSPH_EINVAL, 0, "snapshot field %s is missing", io_fields[k].field);
  for (size_t k = 0; k < s->nparameters; k++) {
    const struct io_param *q = &s->parameters[k];
    const int ok = q->name != NULL && q->name[0] != '\0' &&
                   (q->type == IO_PARAM_STRING ? q->text != NULL
                                               : (q->type == IO_PARAM_DOUBLE ||
                                                  q->type == IO_PARAM_INT) &&
                                                     q->count >= 1 && q->count <= 3);
    if (!ok)
      return io_fail(c, REFSPH_EINVAL, 0, "snapshot parameter %zu (%s) is malformed", k,
                     q->name != NULL ? q->name : "no name");
  }
  return REFSPH_OK;
}

int io_write_snapshot(const char *path, const struct io_snapshot *s, char *errbuf,
                      size_t errlen) {
  struct io_writer w = {{path != NULL ? path : "(null)", errbuf, errlen}, H5I_INVALID_HID,
                        H5I_INVALID_HID};
  hid_t file = H5I_INVALID_HID;
  char *tmp = NULL;
  int rc;
  if (errbuf != NULL && errlen > 0) errbuf[0] = '\0';
  if (path == NULL || path[0] == '\0') return io_fail(&w.c, REFSPH_EINVAL, 0, "no file name given");
  if ((rc = check_snapshot(&w.c, s))) return rc;
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL);

  size_t len = strlen(path) + sizeof ".tmp";
  if ((tmp = malloc(len)) == NULL) return io_fail(&w.c, REFSPH_ENOMEM, 0, "out of memory");
  snprintf(tmp, len, "%s.tmp", path);
  if ((w.dcpl = H5Pcreate(H5P_DATASET_CREATE)) < 0 || H5Pset_obj_track_times(w.dcpl, 0) < 0 ||
      (w.gcpl = H5Pcreate(H5P_GROUP_CREATE)) < 0 || H5Pset_obj_track_times(w.gcpl, 0) < 0) {
    rc = io_fail(&w.c, REFSPH_EIO, 1, "cannot set up HDF5 properties");
    goto fail;
  }
  if ((file = H5Fcreate(tmp, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT)) < 0) {
    rc = io_fail(&w.c, REFSPH_EIO, 1, "cannot create %s", tmp);
    goto fail;
  }
  if ((rc = write_header(&w, file, s)) || (rc = write_units(&w, file, "Units", &s->units)) ||
      (rc = write_units(&w, file, "InternalCodeUnits", &s->units)) ||
      (rc = write_scheme(&w, file, s)) || (rc = write_particles(&w, file, s)))
    goto fail;
  herr_t closed = H5Fclose(file);
  file = H5I_INVALID_HID;
  if (closed < 0) {
    rc = io_fail(&w.c, REFSPH_EIO, 1, "cannot finish writing %s", tmp);
    goto fail;
  }
  if (rename(tmp, path) != 0) {
    rc = io_fail(&w.c, REFSPH_EIO, 0, "cannot rename %s to the final name: %s", tmp,
                 strerror(errno));
    goto fail;
  }
  h5_close(&w.dcpl);
  h5_close(&w.gcpl);
  free(tmp);
  return REFSPH_OK;

fail:
  h5_close(&file);
  h5_close(&w.dcpl);
  h5_close(&w.gcpl);
  if (tmp != NULL) remove(tmp);
  free(tmp);
  H5Eclear2(H5E_DEFAULT);
  return rc;
}
