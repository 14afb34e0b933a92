/**
 * @file io_test_ics.h
 * @brief Test helper shared by test_io.c and fuzz_io.c: build SWIFT initial
 * conditions in memory, mutate their description, write them with the HDF5 API.
 *
 * Everything is static: each test program includes this header once.
 */
#ifndef REFSPH_IO_TEST_ICS_H
#define REFSPH_IO_TEST_ICS_H

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>

#include <hdf5.h>

/** Indices of the six IC datasets. */
enum { ICS_ID, ICS_X, ICS_V, ICS_M, ICS_H, ICS_U, ICS_NDS };

/** How one `/PartType0` dataset is written. */
struct ics_dataset {
  const char *name; /*!< dataset name */
  int omit;         /*!< nonzero: not written */
  hid_t filetype;   /*!< file type (H5T_IEEE_F64LE, H5T_IEEE_F32LE, H5T_STD_U64LE, ...) */
  int rank;         /*!< 1 or 2 */
  size_t rows;      /*!< first dimension */
  size_t cols;      /*!< second dimension (rank 2) */
  int as_string;    /*!< nonzero: written as fixed 8-byte strings instead of numbers */
};

/** A whole IC file: header, units and particle data (owned arrays of n_alloc rows). */
struct ics_file {
  int omit_header;         /*!< no `/Header` group */
  int omit_parttype0;      /*!< no `/PartType0` group */
  int nbox;                /*!< 0 (omit), 1 or 3 `BoxSize` values (2 is a bad case) */
  double box[3];           /*!< `BoxSize` values */
  int dim;                 /*!< `Dimension` (0: omit the attribute) */
  int numpart_len;         /*!< length of `NumPart_Total` (0: omit) */
  long long numpart[7];    /*!< `NumPart_Total` values */
  int write_this_file;     /*!< write `NumPart_ThisFile` = `NumPart_Total` */
  int write_highword;      /*!< write `NumPart_Total_HighWord` = 0 */
  int flag_entropy;        /*!< `Flag_Entropy_ICs` value (-1: omit) */
  int nfiles;              /*!< `NumFilesPerSnapshot` (0: omit) */
  int write_time;          /*!< write `Time` */
  double time;             /*!< its value */
  int write_units;         /*!< write `/Units` */
  int omit_unit;           /*!< index of a unit attribute to leave out (-1: none) */
  double units[5];         /*!< unit values */
  size_t n;                /*!< particles (rows written by default) */
  struct ics_dataset ds[ICS_NDS]; /*!< how each dataset is written */
  uint64_t *id;            /*!< ids (n_alloc) */
  double *x, *v;           /*!< n_alloc * 3 */
  double *m, *h, *u;       /*!< n_alloc */
};

/** @brief Free the arrays of @p f. */
static void ics_free(struct ics_file *f) {
  free(f->id);
  free(f->x);
  free(f->v);
  free(f->m);
  free(f->h);
  free(f->u);
  memset(f, 0, sizeof *f);
}

/**
 * @brief A valid IC description: @p n particles on a jittered lattice in a unit box.
 * Arrays hold n + 1 rows so that a dataset may be written one row longer.
 * @return 0, or -1 if out of memory
 */
static int ics_default(struct ics_file *f, size_t n, int dim) {
  memset(f, 0, sizeof *f);
  const size_t na = n + 1;
  f->id = calloc(na, sizeof *f->id);
  f->x = calloc(na * 3, sizeof *f->x);
  f->v = calloc(na * 3, sizeof *f->v);
  f->m = calloc(na, sizeof *f->m);
  f->h = calloc(na, sizeof *f->h);
  f->u = calloc(na, sizeof *f->u);
  if (!f->id || !f->x || !f->v || !f->m || !f->h || !f->u) {
    ics_free(f);
    return -1;
  }
  f->nbox = 3;
  f->box[0] = 1.0;
  f->box[1] = dim >= 2 ? 1.0 : 0.5;
  f->box[2] = dim >= 3 ? 1.0 : 0.25;
  f->dim = dim;
  f->numpart_len = 7;
  f->numpart[0] = (long long)n;
  f->write_this_file = 1;
  f->write_highword = 1;
  f->flag_entropy = 0;
  f->nfiles = 1;
  f->write_units = 1;
  f->omit_unit = -1;
  for (int k = 0; k < 5; k++) f->units[k] = 1.0;
  f->n = n;
  const double dx = pow(1.0 / (double)n, 1.0 / dim);
  for (size_t i = 0; i < na; i++) {
    f->id[i] = 1000 + 7 * (uint64_t)i;
    for (int k = 0; k < dim; k++) {
      double frac = (double)((i * (k == 0 ? 1 : k == 1 ? 7 : 13)) % 997) / 997.0;
      f->x[3 * i + k] = frac * f->box[k];
      f->v[3 * i + k] = 0.1 * (frac - 0.5);
    }
    f->m[i] = 1.0 / (double)n;
    f->h[i] = 1.2348 * dx;
    f->u[i] = 1.0 + 0.01 * (double)(i % 5);
  }
  static const char *names[ICS_NDS] = {"ParticleIDs", "Coordinates", "Velocities",
                                       "Masses", "SmoothingLength", "InternalEnergy"};
  for (int k = 0; k < ICS_NDS; k++) {
    f->ds[k].name = names[k];
    f->ds[k].filetype = k == ICS_ID ? H5T_STD_U64LE : H5T_IEEE_F64LE;
    f->ds[k].rank = (k == ICS_X || k == ICS_V) ? 2 : 1;
    f->ds[k].rows = n;
    f->ds[k].cols = 3;
  }
  return 0;
}

/** @brief Write a numeric 1-D attribute (n = 0: scalar dataspace). */
static int ics_attr(hid_t loc, const char *name, hid_t filetype, hid_t memtype, size_t n,
                    const void *data) {
  hsize_t dims[1] = {n};
  hid_t sp = n == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, dims, NULL);
  hid_t a = H5Acreate2(loc, name, filetype, sp, H5P_DEFAULT, H5P_DEFAULT);
  int rc = (sp < 0 || a < 0 || H5Awrite(a, memtype, data) < 0) ? -1 : 0;
  if (a >= 0) H5Aclose(a);
  if (sp >= 0) H5Sclose(sp);
  return rc;
}

/** @brief Write one dataset described by @p d from @p data (memtype @p mem, @p maxvalues
 * values available; repeated if the shape asks for more). */
static int ics_dataset_write(hid_t g, const struct ics_dataset *d, hid_t mem, const void *data,
                             size_t maxvalues) {
  if (d->omit) return 0;
  hsize_t dims[2] = {d->rows, d->cols};
  hid_t sp = H5Screate_simple(d->rank, dims, NULL);
  hid_t ty = d->as_string ? H5Tcopy(H5T_C_S1) : H5Tcopy(d->filetype);
  if (d->as_string) H5Tset_size(ty, 8);
  hid_t ds = H5Dcreate2(g, d->name, ty, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  int rc = (sp < 0 || ty < 0 || ds < 0) ? -1 : 0;
  size_t count = d->rows * (d->rank == 2 ? d->cols : 1);
  if (rc == 0 && count > 0) {
    /* Feed the writer exactly `count` values: repeat the source if the shape grew. */
    size_t esize = H5Tget_size(mem), avail = maxvalues;
    unsigned char *buf = malloc(count * (d->as_string ? 8 : esize));
    if (buf == NULL) rc = -1;
    if (rc == 0 && d->as_string) {
      for (size_t i = 0; i < count; i++) memcpy(buf + 8 * i, "string!", 8);
      rc = H5Dwrite(ds, ty, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0 ? -1 : 0;
    } else if (rc == 0) {
      for (size_t i = 0; i < count; i++)
        memcpy(buf + esize * i, (const unsigned char *)data + esize * (i % avail), esize);
      rc = H5Dwrite(ds, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf) < 0 ? -1 : 0;
    }
    free(buf);
  }
  if (ds >= 0) H5Dclose(ds);
  if (ty >= 0) H5Tclose(ty);
  if (sp >= 0) H5Sclose(sp);
  return rc;
}

/** @brief Write @p f to @p path. @return 0 or -1. */
static int ics_write(const char *path, const struct ics_file *f) {
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
  hid_t file = H5Fcreate(path, H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (file < 0) return -1;
  int rc = 0;
  static const char *unit_names[5] = {"Unit mass in cgs (U_M)", "Unit length in cgs (U_L)",
                                      "Unit time in cgs (U_t)", "Unit current in cgs (U_I)",
                                      "Unit temperature in cgs (U_T)"};
  if (!f->omit_header) {
    hid_t g = H5Gcreate2(file, "Header", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (g < 0) rc = -1;
    if (rc == 0 && f->nbox > 0)
      rc |= ics_attr(g, "BoxSize", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, (size_t)f->nbox, f->box);
    if (rc == 0 && f->dim != 0)
      rc |= ics_attr(g, "Dimension", H5T_STD_I32LE, H5T_NATIVE_INT, 1, &f->dim);
    long long zero7[7] = {0};
    if (rc == 0 && f->numpart_len > 0) {
      rc |= ics_attr(g, "NumPart_Total", H5T_STD_U32LE, H5T_NATIVE_LLONG,
                     (size_t)f->numpart_len, f->numpart);
      if (f->write_this_file)
        rc |= ics_attr(g, "NumPart_ThisFile", H5T_STD_I64LE, H5T_NATIVE_LLONG,
                       (size_t)f->numpart_len, f->numpart);
      if (f->write_highword)
        rc |= ics_attr(g, "NumPart_Total_HighWord", H5T_STD_U32LE, H5T_NATIVE_LLONG,
                       (size_t)f->numpart_len, zero7);
    }
    if (rc == 0 && f->flag_entropy >= 0) {
      int fl[7] = {f->flag_entropy};
      rc |= ics_attr(g, "Flag_Entropy_ICs", H5T_STD_I32LE, H5T_NATIVE_INT, 7, fl);
    }
    if (rc == 0 && f->nfiles != 0)
      rc |= ics_attr(g, "NumFilesPerSnapshot", H5T_STD_I32LE, H5T_NATIVE_INT, 1, &f->nfiles);
    if (rc == 0 && f->write_time)
      rc |= ics_attr(g, "Time", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &f->time);
    if (g >= 0) H5Gclose(g);
  }
  if (rc == 0 && f->write_units) {
    hid_t g = H5Gcreate2(file, "Units", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (g < 0) rc = -1;
    /* SWIFT's own makeIC.py files write scalars: use scalars for U_M, arrays elsewhere. */
    for (int k = 0; k < 5 && rc == 0; k++)
      if (k != f->omit_unit)
        rc |= ics_attr(g, unit_names[k], H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, k == 0 ? 0 : 1,
                       &f->units[k]);
    if (g >= 0) H5Gclose(g);
  }
  if (rc == 0 && !f->omit_parttype0) {
    hid_t g = H5Gcreate2(file, "PartType0", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (g < 0) rc = -1;
    const size_t na = f->n + 1;
    /* Signed file types take the same bits as int64 (a negative id stays negative). */
    hid_t idmem = H5Tget_sign(f->ds[ICS_ID].filetype) == H5T_SGN_2 ? H5T_NATIVE_INT64
                                                                   : H5T_NATIVE_UINT64;
    if (rc == 0) rc |= ics_dataset_write(g, &f->ds[ICS_ID], idmem, f->id, na);
    if (rc == 0) rc |= ics_dataset_write(g, &f->ds[ICS_X], H5T_NATIVE_DOUBLE, f->x, 3 * na);
    if (rc == 0) rc |= ics_dataset_write(g, &f->ds[ICS_V], H5T_NATIVE_DOUBLE, f->v, 3 * na);
    if (rc == 0) rc |= ics_dataset_write(g, &f->ds[ICS_M], H5T_NATIVE_DOUBLE, f->m, na);
    if (rc == 0) rc |= ics_dataset_write(g, &f->ds[ICS_H], H5T_NATIVE_DOUBLE, f->h, na);
    if (rc == 0) rc |= ics_dataset_write(g, &f->ds[ICS_U], H5T_NATIVE_DOUBLE, f->u, na);
    if (g >= 0) H5Gclose(g);
  }
  if (H5Fclose(file) < 0) rc = -1;
  return rc;
}

/** @brief Number of HDF5 objects (files, groups, datasets, ...) still open anywhere. */
static ssize_t ics_open_objects(void) {
  return H5Fget_obj_count((hid_t)H5F_OBJ_ALL, H5F_OBJ_ALL);
}

#endif /* REFSPH_IO_TEST_ICS_H */
