/**
 * @file io_read.c
 * @brief Reading SWIFT initial conditions (io_read_ics, io_ics_clean of io.h).
 *
 * The six IC datasets are the IC rows of the names table (io_fields.c); each is
 * found under its singular IC name or its plural snapshot name, so that a snapshot
 * restarts a run. Every check names the file, the object and, where there is one,
 * the particle id.
 */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L
#endif

#include <errno.h>
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "io_internal.h"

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
      const char *bad = !isfinite(val)               ? "finite"
                        : range == 1 && !(val > 0)   ? "> 0"
                        : range == 1 && val < DBL_MIN
                            ? ">= 2.2250738585072014e-308 (the smallest normal float64)"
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

/**
 * @brief Open group @p name of @p file into @p out.
 * @param required nonzero: a missing group is an error; else @p out stays invalid
 */
static int open_group(const struct io_ctx *c, hid_t file, const char *name, int required,
                      hid_t *out) {
  *out = H5I_INVALID_HID;
  htri_t ex = H5Lexists(file, name, H5P_DEFAULT);
  if (ex < 0) return io_fail(c, REFSPH_EIO, 1, "cannot look up /%s", name);
  if (ex == 0) return required ? io_fail(c, REFSPH_EINVAL, 0, "no /%s group", name) : REFSPH_OK;
  if ((*out = H5Gopen2(file, name, H5P_DEFAULT)) < 0)
    return io_fail(c, REFSPH_EINVAL, 1, "cannot open /%s as a group", name);
  return REFSPH_OK;
}

/** @brief Read `BoxSize` (1 or 3 values, each finite and > 0) and `Dimension` of @p hdr. */
static int read_box_dim(const struct io_ctx *c, hid_t hdr, struct io_ics *ics) {
  size_t cnt;
  double box[3];
  int rc = read_attr(c, hdr, "/Header", "BoxSize", H5T_NATIVE_DOUBLE, box, 1, 3, &cnt, 1);
  if (rc) return rc;
  if (cnt == 2)
    return io_fail(c, REFSPH_EINVAL, 0,
                   "attribute BoxSize of /Header has 2 values, must have 1 or 3");
  for (int k = 0; k < 3; k++) {
    ics->box[k] = cnt == 1 ? box[0] : box[k];
    if (!(isfinite(ics->box[k]) && ics->box[k] > 0)) {
      char vb[32];
      return io_fail(c, REFSPH_EINVAL, 0, "BoxSize[%d] of /Header is %s, must be finite and > 0",
                     cnt == 1 ? 0 : k, io_fmt(vb, ics->box[k]));
    }
  }
  int dim = 3;
  if ((rc = read_attr(c, hdr, "/Header", "Dimension", H5T_NATIVE_INT, &dim, 1, 1, &cnt, 0)))
    return rc;
  if (dim < 1 || dim > 3)
    return io_fail(c, REFSPH_EINVAL, 0, "Dimension of /Header is %d, must be 1, 2 or 3", dim);
  ics->dim = dim;
  return REFSPH_OK;
}

/**
 * @brief Read the particle counts of @p hdr into @p total: gas only, one file
 * (`NumPart_Total`, its high word, `NumPart_ThisFile`, `NumFilesPerSnapshot`).
 */
static int read_counts(const struct io_ctx *c, hid_t hdr, long long *total) {
  long long tot[IO_NTYPES] = {0}, high[IO_NTYPES] = {0}, this_file[IO_NTYPES] = {0};
  size_t ntot, nhigh, nthis, cnt;
  int rc;
  if ((rc = read_attr(c, hdr, "/Header", "NumPart_Total", H5T_NATIVE_LLONG, tot, 6, 7, &ntot, 1)) ||
      (rc = read_attr(c, hdr, "/Header", "NumPart_Total_HighWord", H5T_NATIVE_LLONG, high, 1, 7,
                      &nhigh, 0)) ||
      (rc = read_attr(c, hdr, "/Header", "NumPart_ThisFile", H5T_NATIVE_LLONG, this_file, 6, 7,
                      &nthis, 0)))
    return rc;
  for (size_t k = 0; k < ntot; k++) {
    if (tot[k] < 0 || tot[k] > (1LL << 53) || high[k] < 0 || high[k] > (1LL << 20))
      return io_fail(c, REFSPH_EINVAL, 0,
                     "NumPart_Total[%zu] of /Header is %lld (high word %lld), out of range", k,
                     tot[k], high[k]);
    if (k > 0 && (tot[k] != 0 || high[k] != 0))
      return io_fail(c, REFSPH_EINVAL, 0,
                     "NumPart_Total[%zu] of /Header is %lld: only gas particles (PartType0) are "
                     "supported",
                     k, tot[k]);
  }
  *total = tot[0] + (high[0] << 32);
  if (nthis > 0 && this_file[0] != *total)
    return io_fail(c, REFSPH_EINVAL, 0,
                   "NumPart_ThisFile[0] of /Header is %lld but NumPart_Total[0] is %lld: only "
                   "single-file initial conditions are supported",
                   this_file[0], *total);
  int nfiles = 1;
  if ((rc = read_attr(c, hdr, "/Header", "NumFilesPerSnapshot", H5T_NATIVE_INT, &nfiles, 1, 1,
                      &cnt, 0)))
    return rc;
  if (nfiles != 1)
    return io_fail(c, REFSPH_EINVAL, 0,
                   "NumFilesPerSnapshot of /Header is %d: only single-file initial conditions "
                   "are supported",
                   nfiles);
  return REFSPH_OK;
}

/** @brief Read `Flag_Entropy_ICs` (must be 0) and the optional `Time` of @p hdr. */
static int read_flag_time(const struct io_ctx *c, hid_t hdr, struct io_ics *ics) {
  size_t cnt;
  long long flag[IO_NTYPES] = {0};
  int rc = read_attr(c, hdr, "/Header", "Flag_Entropy_ICs", H5T_NATIVE_LLONG, flag, 1, 7, &cnt, 0);
  if (rc) return rc;
  if (flag[0] != 0)
    return io_fail(c, REFSPH_EINVAL, 0,
                   "Flag_Entropy_ICs of /Header is %lld: entropy initial conditions are not "
                   "supported; give InternalEnergy and set Flag_Entropy_ICs to 0",
                   flag[0]);
  double t = 0;
  if ((rc = read_attr(c, hdr, "/Header", "Time", H5T_NATIVE_DOUBLE, &t, 1, 1, &cnt, 0)))
    return rc;
  if (cnt > 0 && !isfinite(t)) {
    char vb[32];
    return io_fail(c, REFSPH_EINVAL, 0, "Time of /Header is %s, must be finite", io_fmt(vb, t));
  }
  ics->has_time = cnt > 0;
  ics->time = t;
  return REFSPH_OK;
}

/** @brief Read and check the `/Header` attributes into @p ics; @p total gets N. */
static int read_header(const struct io_ctx *c, hid_t file, struct io_ics *ics,
                       long long *total) {
  hid_t hdr;
  int rc = open_group(c, file, "Header", 1, &hdr);
  if (rc) return rc;
  if ((rc = read_box_dim(c, hdr, ics)) == REFSPH_OK &&
      (rc = read_counts(c, hdr, total)) == REFSPH_OK)
    rc = read_flag_time(c, hdr, ics);
  h5_close(&hdr);
  return rc;
}

/** @brief Read the optional `/Units` group (all five attributes, each > 0). */
static int read_units(const struct io_ctx *c, hid_t file, struct io_ics *ics) {
  io_units_default(&ics->units);
  hid_t g;
  int rc = open_group(c, file, "Units", 0, &g);
  if (rc || g < 0) return rc;
  double val[5];
  for (int k = 0; k < 5 && rc == REFSPH_OK; k++) {
    size_t cnt;
    rc = read_attr(c, g, "/Units", io_unit_attr_names[k], H5T_NATIVE_DOUBLE, &val[k], 1, 1,
                   &cnt, 1);
    char vb[32];
    if (rc == REFSPH_OK && !(isfinite(val[k]) && val[k] > 0))
      rc = io_fail(c, REFSPH_EINVAL, 0, "%s of /Units is %s, must be finite and > 0",
                   io_unit_attr_names[k], io_fmt(vb, val[k]));
  }
  H5Gclose(g);
  if (rc) return rc;
  ics->units = (struct io_units){val[0], val[1], val[2], val[3], val[4]};
  ics->has_units = 1;
  return REFSPH_OK;
}

void io_ics_clean(struct io_ics *ics) {
  if (ics == NULL) return;
  for (int k = 0; k < IO_FIELD_COUNT; k++) free(ics->field[k]);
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

/** @brief Describe the six IC datasets from the IC rows of the names table. */
static void ic_datasets(struct ic_dataset ds[DS_COUNT]) {
  /* The snapshot (plural) name is accepted too, so that a snapshot restarts a run. */
  static const int rows[DS_COUNT] = {[DS_ID] = IO_FIELD_ID, [DS_X] = IO_FIELD_X,
                                     [DS_V] = IO_FIELD_V,   [DS_M] = IO_FIELD_M,
                                     [DS_H] = IO_FIELD_H,   [DS_U] = IO_FIELD_U};
  const struct io_field *table = io_field_table(NULL);
  for (int k = 0; k < DS_COUNT; k++) {
    const struct io_field *f = &table[rows[k]];
    const int plural = strcmp(f->ic_dataset, f->dataset) != 0;
    ds[k] = (struct ic_dataset){{f->ic_dataset, plural ? f->dataset : NULL},
                                f->field, f->components, k == DS_ID, H5I_INVALID_HID,
                                NULL, 0, 0};
  }
}

/**
 * @brief Open @p path read-only into @p file; a missing or unreadable file gets the
 * system's reason, not HDF5's.
 */
static int open_ics_file(const struct io_ctx *c, const char *path, hid_t *file) {
  struct stat st;
  if (stat(path, &st) != 0) return io_fail(c, REFSPH_EIO, 0, "cannot open: %s", strerror(errno));
  if (S_ISDIR(st.st_mode)) return io_fail(c, REFSPH_EIO, 0, "is a directory, not an HDF5 file");
  FILE *probe = fopen(path, "rb");
  if (probe == NULL) return io_fail(c, REFSPH_EIO, 0, "cannot open: %s", strerror(errno));
  fclose(probe);
#if H5_VERSION_GE(1, 12, 0)
  htri_t is_h5 = H5Fis_accessible(path, H5P_DEFAULT);
#else
  htri_t is_h5 = H5Fis_hdf5(path);
#endif
  if (is_h5 <= 0) return io_fail(c, REFSPH_EIO, is_h5 < 0, "not an HDF5 file");
  if ((*file = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT)) < 0)
    return io_fail(c, REFSPH_EIO, 1, "cannot open the HDF5 file (truncated or corrupted?)");
  return REFSPH_OK;
}

/** @brief Bytes of memory still available (MemAvailable of /proc/meminfo, else physical). */
static double available_memory(void) {
  FILE *fp = fopen("/proc/meminfo", "r");
  if (fp != NULL) {
    char line[256];
    unsigned long long kb;
    while (fgets(line, sizeof line, fp) != NULL)
      if (sscanf(line, "MemAvailable: %llu kB", &kb) == 1) {
        fclose(fp);
        return 1024.0 * (double)kb;
      }
    fclose(fp);
  }
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
  return pages > 0 && page > 0 ? (double)pages * (double)page : HUGE_VAL;
}

/** @brief Refuse a dataset whose claimed rows the file does not store (check_claimed_size). */
static int check_stored(const struct io_ctx *c, const struct ic_dataset *d, size_t n) {
  hid_t ty = H5Dget_type(d->dset), pl = H5Dget_create_plist(d->dset);
  const size_t item = ty >= 0 ? H5Tget_size(ty) : 0;
  const int nfilters = pl >= 0 ? H5Pget_nfilters(pl) : -1;
  h5_close(&ty);
  h5_close(&pl);
  if (item == 0 || nfilters < 0)
    return io_fail(c, REFSPH_EIO, 1, "cannot read the storage of /PartType0/%s", d->name);
  const double want = (double)n * (double)d->components * (double)item;
  const double stored = (double)H5Dget_storage_size(d->dset);
  if (nfilters == 0 && stored < want)
    return io_fail(c, REFSPH_EINVAL, 0,
                   "/PartType0/%s claims %zu particles (%.0f bytes) but the file stores only "
                   "%.0f bytes of it (never written or truncated)", d->name, n, want, stored);
  return REFSPH_OK;
}

/**
 * @brief Refuse a claimed N the file does not store or memory cannot hold, before
 * anything is allocated (jaxsph.hdf5.readers `_check_claimed_n`, `_check_storage`):
 * the six arrays need 80 bytes a particle (twice that in the Python reader); an
 * unfiltered dataset must store all of its bytes (chunks never written read as fill
 * values, a huge claimed N over a tiny file).
 */
static int check_claimed_size(const struct io_ctx *c, const struct ic_dataset ds[DS_COUNT],
                              size_t n) {
  const double need = 80.0 * (double)n, have = available_memory();
  if (need > have)
    return io_fail(c, REFSPH_EINVAL, 0,
                   "NumPart_Total[0] of /Header claims N = %zu particles, which need %.3g GiB "
                   "to read; only %.3g GiB of memory is available", n, need / 1073741824.0,
                   have / 1073741824.0);
  int rc = REFSPH_OK;
  for (int k = 0; k < DS_COUNT && rc == REFSPH_OK; k++) rc = check_stored(c, &ds[k], n);
  return rc;
}


/**
 * @brief Open, size-check, read and check the six datasets @p ds of `/PartType0`
 * group @p grp (N = @p total rows each) into @p ics.
 */
static int read_particles(const struct io_ctx *c, hid_t grp, struct ic_dataset ds[DS_COUNT],
                          long long total, struct io_ics *ics) {
  int rc;
  for (int k = 0; k < DS_COUNT; k++)
    if ((rc = open_ic_dataset(c, grp, &ds[k]))) return rc;
  /* Every length must agree before anything is allocated. */
  for (int k = 0; k < DS_COUNT; k++)
    if (ds[k].n != (hsize_t)total)
      return io_fail(c, REFSPH_EINVAL, 0,
                     "/PartType0/%s has %llu rows but NumPart_Total[0] of /Header is %lld",
                     ds[k].name, (unsigned long long)ds[k].n, total);
  const size_t n = (size_t)total;
  if ((rc = check_claimed_size(c, ds, n))) return rc;
  if ((rc = read_ic_ids(c, &ds[DS_ID], n, &ics->id)) ||
      (rc = read_ic_doubles(c, &ds[DS_X], n, &ics->x)) ||
      (rc = read_ic_doubles(c, &ds[DS_V], n, &ics->v)) ||
      (rc = read_ic_doubles(c, &ds[DS_M], n, &ics->m)) ||
      (rc = read_ic_doubles(c, &ds[DS_H], n, &ics->h)) ||
      (rc = read_ic_doubles(c, &ds[DS_U], n, &ics->u)))
    return rc;
  ics->n = n;
  if ((rc = check_unique_ids(c, ics->id, n, ds[DS_ID].name)) ||
      (rc = check_values(c, &ds[DS_X], ics->x, ics->id, n, ics->dim, 0)) ||
      (rc = check_values(c, &ds[DS_V], ics->v, ics->id, n, ics->dim, 0)) ||
      (rc = check_values(c, &ds[DS_M], ics->m, ics->id, n, ics->dim, 1)) ||
      (rc = check_values(c, &ds[DS_H], ics->h, ics->id, n, ics->dim, 1)) ||
      (rc = check_values(c, &ds[DS_U], ics->u, ics->id, n, ics->dim, 2)))
    return rc;
  return REFSPH_OK;
}

/** The `/Header` attributes a restart file has beyond those of a snapshot. */
static const char *const restart_attrs[] = {"Integrator", "IntegerTime", "TimeLineBegin",
                                            "TimeLineEnd", "TimeStep"};
#define N_RESTART_ATTRS (sizeof restart_attrs / sizeof restart_attrs[0])

/**
 * @brief Whether dataset @p name of @p gas is floating point stored in fewer than 64
 * bits (a float32 snapshot's, enum io_precision); 0 for what is not a readable dataset
 * (reading it reports that).
 */
static int is_single(hid_t gas, const char *name) {
  hid_t d = H5Dopen2(gas, name, H5P_DEFAULT);
  hid_t ty = d < 0 ? H5I_INVALID_HID : H5Dget_type(d);
  const int yes = ty >= 0 && H5Tget_class(ty) == H5T_FLOAT && H5Tget_size(ty) < 8;
  h5_close(&ty);
  h5_close(&d);
  H5Eclear2(H5E_DEFAULT);
  return yes;
}

/**
 * @brief Whether the open file has the restart layout: the restart attributes in
 * `/Header` and every state dataset of the table in `/PartType0` (io_is_restart),
 * the floating-point ones in 64 bits (a float32 snapshot lost bits: not a restart).
 * @return 1, 0, or -1 if HDF5 failed looking
 */
static int has_restart_layout(hid_t file) {
  if (H5Lexists(file, "Header", H5P_DEFAULT) <= 0 ||
      H5Lexists(file, "PartType0", H5P_DEFAULT) <= 0)
    return 0;
  hid_t hdr = H5Gopen2(file, "Header", H5P_DEFAULT);
  hid_t gas = H5Gopen2(file, "PartType0", H5P_DEFAULT);
  int yes = hdr >= 0 && gas >= 0 ? 1 : -1;
  for (size_t k = 0; yes == 1 && k < N_RESTART_ATTRS; k++) {
    const htri_t ex = H5Aexists(hdr, restart_attrs[k]);
    yes = ex < 0 ? -1 : ex > 0;
  }
  const struct io_field *t = io_field_table(NULL);
  for (int k = 0; yes == 1 && k < IO_FIELD_COUNT; k++) {
    if (t[k].ic_dataset == NULL && !io_is_restart_row(k)) continue;
    const htri_t ex = H5Lexists(gas, t[k].dataset, H5P_DEFAULT);
    yes = ex < 0 ? -1 : ex > 0;
    if (yes == 1 && t[k].type == IO_TYPE_DOUBLE && is_single(gas, t[k].dataset)) yes = 0;
  }
  h5_close(&gas);
  h5_close(&hdr);
  return yes;
}

int io_is_restart(const char *path) {
  if (path == NULL) return 0;
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
  struct stat st;
  if (stat(path, &st) != 0 || S_ISDIR(st.st_mode)) return 0;
#if H5_VERSION_GE(1, 12, 0)
  if (H5Fis_accessible(path, H5P_DEFAULT) <= 0) return 0;
#else
  if (H5Fis_hdf5(path) <= 0) return 0;
#endif
  hid_t file = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file < 0) {
    H5Eclear2(H5E_DEFAULT);
    return 0;
  }
  const int yes = has_restart_layout(file) == 1;
  H5Fclose(file);
  H5Eclear2(H5E_DEFAULT);
  return yes;
}

/** @brief Read the fixed- or variable-length string attribute @p name of `/Header`. */
static int read_attr_string(const struct io_ctx *c, hid_t hdr, const char *name, char *out,
                            size_t len) {
  hid_t a = H5Aopen(hdr, name, H5P_DEFAULT), ty = a < 0 ? H5I_INVALID_HID : H5Aget_type(a);
  hid_t sp = a < 0 ? H5I_INVALID_HID : H5Aget_space(a), mem = H5I_INVALID_HID;
  int rc = REFSPH_OK;
  out[0] = '\0';
  if (a < 0 || ty < 0 || sp < 0) {
    rc = io_fail(c, REFSPH_EIO, 1, "cannot open attribute %s of /Header", name);
    goto done;
  }
  if (H5Tget_class(ty) != H5T_STRING || H5Sget_simple_extent_npoints(sp) != 1) {
    rc = io_fail(c, REFSPH_EINVAL, 0, "attribute %s of /Header must be one string", name);
    goto done;
  }
  if (H5Tis_variable_str(ty) > 0) {
    char *v = NULL;
    if ((mem = H5Tcopy(H5T_C_S1)) < 0 || H5Tset_size(mem, H5T_VARIABLE) < 0 ||
        H5Aread(a, mem, &v) < 0) {
      rc = io_fail(c, REFSPH_EIO, 1, "cannot read attribute %s of /Header", name);
      goto done;
    }
    snprintf(out, len, "%s", v != NULL ? v : "");
    H5free_memory(v);
  } else {
    const size_t size = H5Tget_size(ty);
    char *buf = calloc(size + 1, 1);
    if (buf == NULL || (mem = H5Tcopy(ty)) < 0 || H5Aread(a, mem, buf) < 0) {
      free(buf);
      rc = io_fail(c, REFSPH_EIO, 1, "cannot read attribute %s of /Header", name);
      goto done;
    }
    snprintf(out, len, "%s", buf);
    free(buf);
  }
  /* Fixed-length strings may be padded with spaces or NULs. */
  for (size_t k = strlen(out); k > 0 && out[k - 1] == ' '; k--) out[k - 1] = '\0';
done:
  h5_close(&mem);
  h5_close(&sp);
  h5_close(&ty);
  h5_close(&a);
  return rc;
}

/** @brief Read and check the restart attributes of `/Header` into @p ics. */
static int read_restart_header(const struct io_ctx *c, hid_t file, struct io_ics *ics) {
  hid_t hdr;
  int rc = open_group(c, file, "Header", 1, &hdr);
  if (rc) return rc;
  char integrator[32], vb[32], vb2[32];
  size_t cnt;
  double begin = NAN, end = NAN, dt = NAN;
  int64_t tick = 0;
  if ((rc = read_attr_string(c, hdr, "Integrator", integrator, sizeof integrator)) ||
      (rc = read_attr(c, hdr, "/Header", "IntegerTime", H5T_NATIVE_INT64, &tick, 1, 1, &cnt,
                      1)) ||
      (rc = read_attr(c, hdr, "/Header", "TimeLineBegin", H5T_NATIVE_DOUBLE, &begin, 1, 1,
                      &cnt, 1)) ||
      (rc = read_attr(c, hdr, "/Header", "TimeLineEnd", H5T_NATIVE_DOUBLE, &end, 1, 1, &cnt,
                      1)) ||
      (rc = read_attr(c, hdr, "/Header", "TimeStep", H5T_NATIVE_DOUBLE, &dt, 1, 1, &cnt, 1)))
    goto done;
  if (strcmp(integrator, "bins") == 0)
    ics->integrator = REFSPH_INTEGRATOR_BINS;
  else if (strcmp(integrator, "global") == 0)
    ics->integrator = REFSPH_INTEGRATOR_GLOBAL;
  else {
    for (char *q = integrator; *q != '\0'; q++)
      if ((unsigned char)*q < 0x20 || (unsigned char)*q > 0x7e) *q = '?'; /* one printable line */
    rc = io_fail(c, REFSPH_EINVAL, 0, "Integrator of /Header is '%.40s', must be bins or global",
                 integrator);
    goto done;
  }
  const int has_line = !isnan(begin) || !isnan(end);
  if (has_line && !(isfinite(begin) && isfinite(end) && end > begin)) {
    rc = io_fail(c, REFSPH_EINVAL, 0, "TimeLineBegin, TimeLineEnd of /Header are %s, %s: must "
                 "be finite with TimeLineEnd > TimeLineBegin (or both NaN: no time line)",
                 io_fmt(vb, begin), io_fmt(vb2, end));
    goto done;
  }
  if (ics->integrator == REFSPH_INTEGRATOR_BINS && !has_line) {
    rc = io_fail(c, REFSPH_EINVAL, 0, "Integrator of /Header is bins but TimeLineBegin and "
                 "TimeLineEnd are NaN: a time-bin state needs its time line");
    goto done;
  }
  if (tick < 0 || tick > ((int64_t)1 << 57)) {
    rc = io_fail(c, REFSPH_EINVAL, 0, "IntegerTime of /Header is %lld, must be from 0 to 2^57",
                 (long long)tick);
    goto done;
  }
  if (!(dt > 0)) {
    rc = io_fail(c, REFSPH_EINVAL, 0, "TimeStep of /Header is %s, must be > 0 (inf for none)",
                 io_fmt(vb, dt));
    goto done;
  }
  ics->tick = tick;
  ics->time_begin = begin;
  ics->time_end = end;
  ics->dt = dt;
done:
  h5_close(&hdr);
  return rc;
}

/**
 * @brief Read the state rows of a restart file (io_is_restart_row) into ics->field, each
 * checked: N rows, finite, components beyond Dimension 0 (not for the curl), bins
 * integers 0 .. 56.
 */
static int read_restart_fields(const struct io_ctx *c, hid_t grp, struct io_ics *ics) {
  const struct io_field *t = io_field_table(NULL);
  int rc = REFSPH_OK;
  for (int k = 0; k < IO_FIELD_COUNT && rc == REFSPH_OK; k++) {
    if (!io_is_restart_row(k)) continue;
    const int is_bin = t[k].type == IO_TYPE_INT8;
    struct ic_dataset d = {{t[k].dataset, NULL}, t[k].field, t[k].components, is_bin,
                           H5I_INVALID_HID, NULL, 0, 0};
    if ((rc = open_ic_dataset(c, grp, &d)) == REFSPH_OK) {
      if (d.n != (hsize_t)ics->n)
        rc = io_fail(c, REFSPH_EINVAL, 0,
                     "/PartType0/%s has %llu rows but NumPart_Total[0] of /Header is %zu",
                     d.name, (unsigned long long)d.n, ics->n);
      if (rc == REFSPH_OK) rc = check_stored(c, &d, ics->n);
      if (rc == REFSPH_OK) rc = read_ic_doubles(c, &d, ics->n, &ics->field[k]);
      if (rc == REFSPH_OK)
        rc = check_values(c, &d, ics->field[k], ics->id, ics->n,
                          k == IO_FIELD_ROT_V ? 3 : ics->dim, 0);
      for (size_t i = 0; rc == REFSPH_OK && is_bin && i < ics->n; i++) {
        const double b = ics->field[k][i];
        char vb[32];
        if (!(b >= 0 && b <= 56))
          rc = io_fail(c, REFSPH_EINVAL, 0, "time_bin of particle %lld is %s, must be from 0 "
                       "to 56 (/PartType0/%s)", (long long)ics->id[i], io_fmt(vb, b), d.name);
      }
    }
    h5_close(&d.dset);
  }
  return rc;
}

int io_read_ics(const char *path, struct io_ics *ics, char *errbuf, size_t errlen) {
  const struct io_ctx c = {path != NULL ? path : "(null)", errbuf, errlen};
  hid_t file = H5I_INVALID_HID, grp = H5I_INVALID_HID;
  struct ic_dataset ds[DS_COUNT];
  ic_datasets(ds);
  int rc = REFSPH_OK;
  if (errbuf != NULL && errlen > 0) errbuf[0] = '\0';
  if (ics == NULL || path == NULL) return io_fail(&c, REFSPH_EINVAL, 0, "no file or output given");
  memset(ics, 0, sizeof *ics);
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
  if ((rc = open_ics_file(&c, path, &file))) return rc;

  long long total = 0;
  if ((rc = read_header(&c, file, ics, &total)) || (rc = read_units(&c, file, ics))) goto done;
  if (total == 0) {
    rc = io_fail(&c, REFSPH_EINVAL, 0, "no gas particles: NumPart_Total[0] of /Header is 0");
    goto done;
  }
  if ((rc = open_group(&c, file, "PartType0", 1, &grp))) goto done;
  if ((rc = read_particles(&c, grp, ds, total, ics))) goto done;
  /* A restart file: the whole state (formats.md §2 "Restart files"). */
  const int restart = has_restart_layout(file);
  if (restart < 0) {
    rc = io_fail(&c, REFSPH_EIO, 1, "cannot look up the restart datasets");
    goto done;
  }
  if (restart && (rc = read_restart_header(&c, file, ics)) == REFSPH_OK &&
      (rc = read_restart_fields(&c, grp, ics)) == REFSPH_OK)
    ics->restart = 1;

done:
  for (int k = 0; k < DS_COUNT; k++) h5_close(&ds[k].dset);
  h5_close(&grp);
  if (file >= 0 && H5Fclose(file) < 0 && rc == REFSPH_OK)
    rc = io_fail(&c, REFSPH_EIO, 1, "cannot close the file");
  H5Eclear2(H5E_DEFAULT);
  if (rc != REFSPH_OK) io_ics_clean(ics);
  return rc;
}
