/**
 * @file io_write.c
 * @brief Writing swiftsimio-readable snapshots (io_write_snapshot of io.h).
 *
 * Every numeric attribute is a 1-, 3- or 7-element array and every dataset carries
 * its five unit exponents (names table of io_fields.c); the file is written under a
 * temporary name and renamed, without time stamps, so equal inputs give equal files.
 * The floating-point datasets are 64-bit, or 32-bit except Coordinates with
 * IO_PRECISION_FLOAT32 (io_snapshot.precision, `/Header OutputPrecision`).
 */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L
#endif

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "io_internal.h"
#include "kernel.h"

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
      (rc = write_attr_1i(w, g, at, "ErrorCode", s->error_code)) ||
      (rc = write_attr_s(w, g, at, "Integrator",
                         s->integrator != NULL ? s->integrator : "global")) ||
      (rc = write_attr(w, g, at, "IntegerTime", H5T_STD_I64LE, H5T_NATIVE_INT64, 1,
                       &s->tick)) ||
      (rc = write_attr_1d(w, g, at, "TimeLineBegin", s->time_begin)) ||
      (rc = write_attr_1d(w, g, at, "TimeLineEnd", s->time_end)) ||
      (rc = write_attr_s(w, g, at, "OutputPrecision", io_precision_name(s->precision))))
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
  io_units_array(u, val);
  for (int k = 0; k < 5 && rc == REFSPH_OK; k++)
    rc = write_attr_1d(w, g, name, io_unit_attr_names[k], val[k]);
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
  /* The kernel_name() fallback: anything but Wendland C2 is the cubic spline. */
  const int kernel = p->kernel == REFSPH_KERNEL_WENDLAND_C2 ? REFSPH_KERNEL_WENDLAND_C2
                                                          : REFSPH_KERNEL_CUBIC_SPLINE;
  const double gk = kernel_support(kernel, p->dim);
  const double vd = p->dim == 1 ? 2.0 : p->dim == 2 ? KERNEL_PI : 4.0 * KERNEL_PI / 3.0;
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
      used += snprintf(buf + used, len - (size_t)used, " %s", io_unit_cgs_names[k]);
    else
      used += snprintf(buf + used, len - (size_t)used, " %s^%g", io_unit_cgs_names[k], e[k]);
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
  io_units_array(&s->units, units);
  for (int k = 0; k < 5; k++)
    if (e[k] != 0) factor *= pow(units[k], e[k]);
  cgs_expression(factor, e, expr, sizeof expr);
  for (int k = 0; k < 5 && rc == REFSPH_OK; k++)
    rc = write_attr_1d(w, d, where, io_unit_exp_names[k], e[k]);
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

/**
 * @brief Write one `/PartType0` dataset (row @p k of the table) with its attributes.
 * With IO_PRECISION_FLOAT32 a floating-point row other than Coordinates is stored as
 * 32-bit floats, each double rounded to the nearest float (C's conversion, IEEE
 * round-to-nearest-even, as numpy's astype(float32) in jaxsph/hdf5/writers.py).
 */
static int write_field(const struct io_writer *w, hid_t grp, int k,
                       const struct io_snapshot *s, const void *data) {
  const struct io_field *f = &io_field_table(NULL)[k];
  const int is_id = k == IO_FIELD_ID;
  char where[96];
  snprintf(where, sizeof where, "/PartType0/%s", f->dataset);
  hsize_t dims[2] = {s->n, 3};
  hid_t filetype = H5T_IEEE_F64LE, memtype = H5T_NATIVE_DOUBLE;
  float *single = NULL;
  if (f->type == IO_TYPE_INT8) filetype = H5T_STD_I8LE; /* HDF5 converts the doubles */
  if (f->type == IO_TYPE_DOUBLE && k != IO_FIELD_X && s->precision == IO_PRECISION_FLOAT32) {
    const size_t count = s->n * (size_t)f->components;
    if ((single = malloc(count * sizeof *single)) == NULL)
      return io_fail(&w->c, REFSPH_ENOMEM, 0, "out of memory writing %s", where);
    const double *v = data;
    for (size_t i = 0; i < count; i++) single[i] = (float)v[i];
    filetype = H5T_IEEE_F32LE;
    memtype = H5T_NATIVE_FLOAT;
    data = single;
  }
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
  free(single);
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
    const double *v_snapshot = s->field[IO_FIELD_V_SNAPSHOT] != NULL
                                   ? s->field[IO_FIELD_V_SNAPSHOT]
                                   : s->field[IO_FIELD_V];
    const void *data = k == IO_FIELD_ID            ? (const void *)s->id
                       : k == IO_FIELD_ENTROPY     ? (const void *)a_ent
                       : k == IO_FIELD_V_SNAPSHOT ? (const void *)v_snapshot
                                                   : (const void *)s->field[k];
    rc = write_field(w, g, k, s, data);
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
    if (k != IO_FIELD_ID && k != IO_FIELD_ENTROPY && k != IO_FIELD_V_SNAPSHOT &&
        s->field[k] == NULL)
      return io_fail(c, REFSPH_EINVAL, 0, "snapshot field %s is missing",
                     io_field_table(NULL)[k].field);
  for (size_t i = 0; i < s->n; i++) {
    const double b = s->field[IO_FIELD_TIME_BIN][i];
    if (!(b >= 0 && b <= 127 && b == floor(b)))
      return io_fail(c, REFSPH_EINVAL, 0, "time_bin of particle %lld is %g, must be an "
                     "integer from 0 to 127", (long long)s->id[i], b);
  }
  if (s->precision != IO_PRECISION_FLOAT64 && s->precision != IO_PRECISION_FLOAT32)
    return io_fail(c, REFSPH_EINVAL, 0, "snapshot precision is %d, must be IO_PRECISION_FLOAT64 "
                   "or IO_PRECISION_FLOAT32", s->precision);
  if (s->integrator != NULL && strcmp(s->integrator, "bins") != 0 &&
      strcmp(s->integrator, "global") != 0)
    return io_fail(c, REFSPH_EINVAL, 0, "snapshot integrator is '%s', must be bins or global",
                   s->integrator);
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
