/**
 * @file test_io.c
 * @brief Tests of io.c: IC reading (valid variants and every bad-input class),
 * snapshot writing (read back, attributes swiftsimio needs, reproducible bytes),
 * atomic replacement, the names table, and no leaked HDF5 handles.
 *
 * A CTest program: prints one line per failing check (naming the case) and exits
 * non-zero if any failed.
 */
#define _XOPEN_SOURCE 700

#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <ftw.h>
#include <hdf5.h>

#include "io.h"
#include "io_test_ics.h"

static int failures = 0;
static int checks = 0;
static char tmpdir[256];

#define CHECK(cond, ...)                                     \
  do {                                                       \
    checks++;                                                \
    if (!(cond)) {                                           \
      failures++;                                            \
      fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);   \
      fprintf(stderr, __VA_ARGS__);                          \
      fputc('\n', stderr);                                   \
    }                                                        \
  } while (0)

/** @brief Path of @p name inside the test directory (static buffer rotation). */
static const char *tpath(const char *name) {
  static char buf[8][512];
  static int k = 0;
  k = (k + 1) % 8;
  snprintf(buf[k], sizeof buf[k], "%s/%s", tmpdir, name);
  return buf[k];
}

/** @brief True if @p path exists. */
static int exists(const char *path) {
  struct stat st;
  return stat(path, &st) == 0;
}

/** @brief nftw callback removing everything. */
static int rm_cb(const char *p, const struct stat *sb, int flag, struct FTW *ftw) {
  (void)sb, (void)flag, (void)ftw;
  return remove(p);
}

/** @brief Read a whole file into a new buffer. */
static unsigned char *slurp(const char *path, size_t *len) {
  FILE *fp = fopen(path, "rb");
  if (fp == NULL) return NULL;
  fseek(fp, 0, SEEK_END);
  long sz = ftell(fp);
  fseek(fp, 0, SEEK_SET);
  unsigned char *buf = malloc(sz > 0 ? (size_t)sz : 1);
  *len = buf ? fread(buf, 1, (size_t)sz, fp) : 0;
  fclose(fp);
  return buf;
}

/** @brief Write @p len bytes of @p buf to @p path. */
static void spit(const char *path, const void *buf, size_t len) {
  FILE *fp = fopen(path, "wb");
  if (fp == NULL) return;
  fwrite(buf, 1, len, fp);
  fclose(fp);
}

/**
 * @brief Read @p path expecting failure with @p code and a message containing each of
 * the NULL-terminated substrings; also checks no handle leaked and ics was emptied.
 */
static void expect_error(const char *label, const char *path, int code, ...) {
  struct io_ics ics;
  char msg[512] = "unset";
  int rc = io_read_ics(path, &ics, msg, sizeof msg);
  CHECK(rc == code, "%s: expected code %d, got %d (%s)", label, code, rc, msg);
  if (getenv("TEST_IO_VERBOSE")) printf("%-28s -> %d %s\n", label, rc, msg);
  CHECK(msg[0] != '\0' && strchr(msg, '\n') == NULL, "%s: message empty or multi-line: '%s'",
        label, msg);
  CHECK(ics.n == 0 && ics.x == NULL && ics.id == NULL, "%s: ics not emptied on failure", label);
  CHECK(ics_open_objects() == 0, "%s: %zd HDF5 objects left open", label, ics_open_objects());
  va_list ap;
  va_start(ap, code);
  for (const char *s = va_arg(ap, const char *); s != NULL; s = va_arg(ap, const char *))
    CHECK(strstr(msg, s) != NULL, "%s: message '%s' does not contain '%s'", label, msg, s);
  va_end(ap);
  io_ics_clean(&ics);
}

/** @brief Write @p f and expect the reader to fail (see expect_error). */
#define EXPECT_IC_ERROR(label, f, code, ...)                            \
  do {                                                                  \
    const char *p_ = tpath("bad.hdf5");                                 \
    CHECK(ics_write(p_, (f)) == 0, "%s: could not write the IC", label); \
    expect_error(label, p_, code, __VA_ARGS__, (const char *)NULL);     \
  } while (0)

/* ------------------------------------------------------------------------- */

/** @brief A valid file reads back exactly, in several accepted variants. */
static void test_read_valid(void) {
  for (int variant = 0; variant < 7; variant++) {
    const int dim = variant == 1 ? 1 : variant == 2 ? 2 : 3;
    struct ics_file f;
    CHECK(ics_default(&f, 27, dim) == 0, "alloc");
    switch (variant) {
      case 1: /* 1D, scalar box, float32 data, int32 ids, no units */
        f.nbox = 1;
        f.box[0] = 2.0;
        for (int k = ICS_X; k < ICS_NDS; k++) f.ds[k].filetype = H5T_IEEE_F32LE;
        for (size_t i = 0; i < f.n; i++) { /* exactly representable in float */
          f.x[3 * i] = (double)i / 32.0;
          f.v[3 * i] = 0.25;
          f.m[i] = 0.5;
          f.h[i] = 0.125;
          f.u[i] = 1.5;
        }
        f.ds[ICS_ID].filetype = H5T_STD_I32BE;
        f.write_units = 0;
        break;
      case 2: /* 2D, plural snapshot names, 6-element NumPart_Total, a Time */
        f.ds[ICS_H].name = "SmoothingLengths";
        f.ds[ICS_U].name = "InternalEnergies";
        f.numpart_len = 6;
        f.write_time = 1;
        f.time = 0.125;
        break;
      case 3: /* no Dimension attribute: 3D; no optional header attributes */
        f.dim = 0;
        f.write_this_file = f.write_highword = 0;
        f.flag_entropy = -1;
        f.nfiles = 0;
        break;
      case 4: /* physical units */
        f.units[0] = 1.98841e33;
        f.units[1] = 3.08567758e21;
        f.units[2] = 3.15576e16;
        break;
      case 5: /* a single particle */
        f.n = 1;
        f.numpart[0] = 1;
        for (int k = 0; k < ICS_NDS; k++) f.ds[k].rows = 1;
        break;
      case 6: /* int64 ids with a negative value */
        f.ds[ICS_ID].filetype = H5T_STD_I64LE;
        f.id[3] = (uint64_t)(int64_t)-5;
        break;
    }
    const char *p = tpath("valid.hdf5");
    CHECK(ics_write(p, &f) == 0, "variant %d: write", variant);
    struct io_ics ics;
    char msg[512] = "";
    int rc = io_read_ics(p, &ics, msg, sizeof msg);
    CHECK(rc == REFSPH_OK, "variant %d: read failed: %s", variant, msg);
    CHECK(ics_open_objects() == 0, "variant %d: HDF5 objects left open", variant);
    if (rc == REFSPH_OK) {
      CHECK(ics.n == f.n, "variant %d: n = %zu", variant, ics.n);
      CHECK(ics.dim == (f.dim ? f.dim : 3), "variant %d: dim = %d", variant, ics.dim);
      for (int k = 0; k < 3; k++)
        CHECK(ics.box[k] == (f.nbox == 1 ? f.box[0] : f.box[k]), "variant %d: box[%d] = %g",
              variant, k, ics.box[k]);
      CHECK(ics.has_time == f.write_time && ics.time == (f.write_time ? f.time : 0),
            "variant %d: time", variant);
      CHECK(ics.has_units == f.write_units, "variant %d: has_units", variant);
      if (f.write_units)
        CHECK(ics.units.mass == f.units[0] && ics.units.length == f.units[1] &&
                  ics.units.time == f.units[2] && ics.units.current == f.units[3] &&
                  ics.units.temperature == f.units[4],
              "variant %d: units", variant);
      int bad = 0;
      for (size_t i = 0; i < ics.n; i++) {
        int64_t want_id = variant == 6 && i == 3 ? -5 : (int64_t)f.id[i];
        bad |= ics.id[i] != want_id;
        bad |= ics.m[i] != f.m[i] || ics.h[i] != f.h[i] || ics.u[i] != f.u[i];
        for (int k = 0; k < 3; k++)
          bad |= ics.x[3 * i + k] != f.x[3 * i + k] || ics.v[3 * i + k] != f.v[3 * i + k];
      }
      CHECK(!bad, "variant %d: arrays differ from what was written", variant);
    }
    io_ics_clean(&ics);
    CHECK(ics.n == 0 && ics.x == NULL, "variant %d: io_ics_clean", variant);
    ics_free(&f);
  }
  io_ics_clean(NULL); /* accepts NULL */
}

/** @brief Files that cannot be opened as HDF5. */
static void test_read_bad_files(void) {
  expect_error("missing file", tpath("does_not_exist.hdf5"), REFSPH_EIO, "does_not_exist.hdf5",
               "No such file", (const char *)NULL);
  expect_error("directory", tmpdir, REFSPH_EIO, "directory", (const char *)NULL);
  const char *txt = tpath("text.hdf5");
  spit(txt, "this is not an HDF5 file\n", 25);
  expect_error("text file", txt, REFSPH_EIO, "not an HDF5 file", (const char *)NULL);
  const char *empty = tpath("empty.hdf5");
  spit(empty, "", 0);
  expect_error("empty file", empty, REFSPH_EIO, "empty.hdf5", (const char *)NULL);

  struct ics_file f;
  ics_default(&f, 64, 3);
  const char *good = tpath("good.hdf5");
  ics_write(good, &f);
  ics_free(&f);
  size_t len = 0;
  unsigned char *buf = slurp(good, &len);
  CHECK(buf != NULL && len > 1000, "could not read back the valid file");
  const size_t cuts[] = {8, 100, len / 2, len - 1};
  for (size_t k = 0; buf != NULL && k < sizeof cuts / sizeof cuts[0]; k++) {
    char label[64];
    snprintf(label, sizeof label, "truncated at %zu of %zu bytes", cuts[k], len);
    const char *p = tpath("truncated.hdf5");
    spit(p, buf, cuts[k]);
    expect_error(label, p, REFSPH_EIO, "truncated.hdf5", (const char *)NULL);
  }
  free(buf);
}

/** @brief Every bad-content class gives EINVAL and names what is wrong. */
static void test_read_bad_content(void) {
  struct ics_file f;
  const int n = 20;
#define FRESH(dim) (ics_free(&f), ics_default(&f, n, (dim)))
  ics_default(&f, n, 3);

  FRESH(3), f.omit_header = 1;
  EXPECT_IC_ERROR("no header", &f, REFSPH_EINVAL, "/Header");
  FRESH(3), f.nbox = 0;
  EXPECT_IC_ERROR("no BoxSize", &f, REFSPH_EINVAL, "BoxSize");
  FRESH(3), f.nbox = 2;
  EXPECT_IC_ERROR("BoxSize of 2", &f, REFSPH_EINVAL, "BoxSize", "2 values");
  FRESH(3), f.box[1] = -1;
  EXPECT_IC_ERROR("BoxSize < 0", &f, REFSPH_EINVAL, "BoxSize[1]", "-1");
  FRESH(3), f.box[2] = NAN;
  EXPECT_IC_ERROR("BoxSize nan", &f, REFSPH_EINVAL, "BoxSize[2]");
  FRESH(3), f.numpart_len = 0;
  EXPECT_IC_ERROR("no NumPart_Total", &f, REFSPH_EINVAL, "NumPart_Total");
  FRESH(3), f.numpart_len = 3;
  EXPECT_IC_ERROR("NumPart_Total of 3", &f, REFSPH_EINVAL, "NumPart_Total", "3 values");
  FRESH(3), f.numpart[1] = 5;
  EXPECT_IC_ERROR("dark matter", &f, REFSPH_EINVAL, "NumPart_Total[1]", "only gas");
  FRESH(3), f.flag_entropy = 1;
  EXPECT_IC_ERROR("entropy ICs", &f, REFSPH_EINVAL, "Flag_Entropy_ICs");
  FRESH(3), f.dim = 4;
  EXPECT_IC_ERROR("Dimension 4", &f, REFSPH_EINVAL, "Dimension", "4");
  FRESH(3), f.nfiles = 2;
  EXPECT_IC_ERROR("two files", &f, REFSPH_EINVAL, "NumFilesPerSnapshot");
  FRESH(3), f.write_units = 1, f.omit_unit = 1;
  EXPECT_IC_ERROR("missing unit", &f, REFSPH_EINVAL, "/Units", "Unit length in cgs (U_L)");
  FRESH(3), f.units[2] = 0;
  EXPECT_IC_ERROR("zero unit", &f, REFSPH_EINVAL, "Unit time in cgs (U_t)", "> 0");
  FRESH(3), f.omit_parttype0 = 1;
  EXPECT_IC_ERROR("no PartType0", &f, REFSPH_EINVAL, "/PartType0");

  /* A Dimension the data contradicts: non-zero coordinates or velocities beyond it. */
  FRESH(2), f.x[3 * 4 + 2] = 0.5;
  EXPECT_IC_ERROR("z in 2D", &f, REFSPH_EINVAL, "Dimension is 2", "x[2] of particle 1028",
                  "Coordinates");
  FRESH(1), f.v[3 * 2 + 1] = 0.1;
  EXPECT_IC_ERROR("vy in 1D", &f, REFSPH_EINVAL, "Dimension is 1", "v[1] of particle 1014",
                  "Velocities");

  /* Missing datasets (and the plural alternative is named). */
  static const char *missing_names[ICS_NDS] = {"ParticleIDs", "Coordinates", "Velocities",
                                               "Masses", "SmoothingLength", "InternalEnergy"};
  for (int k = 0; k < ICS_NDS; k++) {
    char label[64];
    snprintf(label, sizeof label, "missing %s", missing_names[k]);
    FRESH(3), f.ds[k].omit = 1;
    EXPECT_IC_ERROR(label, &f, REFSPH_EINVAL, missing_names[k]);
  }
  FRESH(3), f.ds[ICS_H].omit = 1;
  EXPECT_IC_ERROR("missing h names plural", &f, REFSPH_EINVAL,
                  "SmoothingLength (or SmoothingLengths)");
  FRESH(3), f.ds[ICS_M].name = "Mass";
  EXPECT_IC_ERROR("renamed Masses", &f, REFSPH_EINVAL, "no dataset Masses");

  /* Wrong shapes and types. */
  FRESH(3), f.ds[ICS_X].cols = 2;
  EXPECT_IC_ERROR("Coordinates N x 2", &f, REFSPH_EINVAL, "Coordinates", "(20, 2)", "(N, 3)");
  FRESH(3), f.ds[ICS_V].rank = 1, f.ds[ICS_V].rows = 60;
  EXPECT_IC_ERROR("Velocities flat", &f, REFSPH_EINVAL, "Velocities", "(60)", "(N, 3)");
  FRESH(3), f.ds[ICS_M].rank = 2;
  EXPECT_IC_ERROR("Masses N x 3", &f, REFSPH_EINVAL, "Masses", "(20, 3)", "(N)");
  FRESH(3), f.ds[ICS_ID].filetype = H5T_IEEE_F64LE;
  EXPECT_IC_ERROR("float ids", &f, REFSPH_EINVAL, "ParticleIDs", "floating point", "integer");
  FRESH(3), f.ds[ICS_U].as_string = 1;
  EXPECT_IC_ERROR("string u", &f, REFSPH_EINVAL, "InternalEnergy", "string");
  FRESH(3), f.ds[ICS_H].filetype = H5T_STD_I32LE;
  EXPECT_IC_ERROR("integer h", &f, REFSPH_EINVAL, "SmoothingLength", "integer",
                  "floating point");

  /* Lengths that disagree, and N = 0. */
  FRESH(3), f.ds[ICS_M].rows = n - 1;
  EXPECT_IC_ERROR("short Masses", &f, REFSPH_EINVAL, "Masses", "19 rows", "NumPart_Total");
  FRESH(3), f.ds[ICS_X].rows = n + 1;
  EXPECT_IC_ERROR("long Coordinates", &f, REFSPH_EINVAL, "Coordinates", "21 rows");
  FRESH(3), f.numpart[0] = n + 5;
  EXPECT_IC_ERROR("NumPart_Total too big", &f, REFSPH_EINVAL, "NumPart_Total[0]", "25");
  FRESH(3), f.numpart[0] = 0;
  for (int k = 0; k < ICS_NDS; k++) f.ds[k].rows = 0;
  EXPECT_IC_ERROR("N = 0", &f, REFSPH_EINVAL, "no gas particles");
  FRESH(3), f.numpart[0] = 0;
  EXPECT_IC_ERROR("N = 0 header", &f, REFSPH_EINVAL, "NumPart_Total[0]");

  /* Values: non-finite in every field (naming field and particle id), ranges. */
  FRESH(3), f.x[3 * 5 + 1] = NAN;
  EXPECT_IC_ERROR("nan x", &f, REFSPH_EINVAL, "x[1] of particle 1035", "nan", "Coordinates");
  FRESH(3), f.v[3 * 7] = INFINITY;
  EXPECT_IC_ERROR("inf v", &f, REFSPH_EINVAL, "v[0] of particle 1049", "inf", "Velocities");
  FRESH(3), f.m[0] = NAN;
  EXPECT_IC_ERROR("nan m", &f, REFSPH_EINVAL, "m of particle 1000", "finite", "Masses");
  FRESH(3), f.h[19] = -INFINITY;
  EXPECT_IC_ERROR("-inf h", &f, REFSPH_EINVAL, "h of particle 1133", "SmoothingLength");
  FRESH(3), f.u[3] = NAN;
  EXPECT_IC_ERROR("nan u", &f, REFSPH_EINVAL, "u of particle 1021", "InternalEnergy");
  FRESH(3), f.m[2] = -0.5;
  EXPECT_IC_ERROR("negative m", &f, REFSPH_EINVAL, "m of particle 1014 is -0.5, must be > 0");
  FRESH(3), f.h[2] = 0;
  EXPECT_IC_ERROR("zero h", &f, REFSPH_EINVAL, "h of particle 1014 is 0, must be > 0");
  FRESH(3), f.u[9] = -1;
  EXPECT_IC_ERROR("negative u", &f, REFSPH_EINVAL, "u of particle 1063 is -1, must be >= 0");

  /* Ids: duplicates (naming the id) and unsigned values beyond int64. */
  FRESH(3), f.id[11] = f.id[4];
  EXPECT_IC_ERROR("duplicate ids", &f, REFSPH_EINVAL, "id 1028", "more than one");
  FRESH(3), f.id[6] = UINT64_MAX;
  EXPECT_IC_ERROR("id > int64", &f, REFSPH_EINVAL, "18446744073709551615", "ParticleIDs");
#undef FRESH
  ics_free(&f);

  /* Argument errors. */
  char msg[128] = "";
  CHECK(io_read_ics(NULL, NULL, msg, sizeof msg) == REFSPH_EINVAL && msg[0], "NULL arguments");
  struct io_ics ics;
  CHECK(io_read_ics(tpath("nothing"), &ics, NULL, 0) == REFSPH_EIO, "NULL errbuf accepted");
}

/* ------------------------------------------------------------------------- */

/** Arrays behind a test snapshot. */
struct snap_data {
  size_t n;
  int64_t *id;
  double *f[IO_FIELD_COUNT];
  struct io_param params[4];
};

/** @brief Run parameters as the engine's defaults (without linking the engine). */
static void test_params(struct refsph_params *p, int dim) {
  memset(p, 0, sizeof *p);
  p->dim = dim;
  p->box[0] = p->box[1] = p->box[2] = 1;
  p->kernel = REFSPH_KERNEL_CUBIC_SPLINE;
  p->eta = 1.2348;
  p->h_tolerance = 1e-12;
  p->max_h_iterations = 50;
  p->h_max = INFINITY;
  p->gamma = 5.0 / 3.0;
  p->alpha = 0.8;
  p->cfl = 0.1;
  p->max_volume_change = 1.4;
  p->dt_max = INFINITY;
  p->threads = 1;
  p->max_parts_per_cell = 400;
}

/** @brief Fill a snapshot of @p n particles with distinct values per field. */
static void snap_make(struct snap_data *d, struct io_snapshot *s, size_t n, int dim) {
  memset(d, 0, sizeof *d);
  memset(s, 0, sizeof *s);
  d->n = n;
  d->id = malloc(n * sizeof *d->id);
  size_t nt;
  const struct io_field *t = io_field_table(&nt);
  for (size_t k = 0; k < nt; k++) {
    if (k == IO_FIELD_ID || k == IO_FIELD_ENTROPY) continue;
    d->f[k] = malloc(n * (size_t)t[k].components * sizeof(double));
    for (size_t i = 0; i < n * (size_t)t[k].components; i++)
      d->f[k][i] = t[k].type == IO_TYPE_INT8 ? (double)((k + i) % 57)
                                             : 0.5 + (double)k + (double)i / (double)(4 * n);
    s->field[k] = d->f[k];
  }
  for (size_t i = 0; i < n; i++) {
    d->id[i] = (int64_t)(n - i) * 3;
    for (int c = dim; c < 3; c++)
      d->f[IO_FIELD_X][3 * i + c] = d->f[IO_FIELD_V][3 * i + c] =
          d->f[IO_FIELD_V_SNAPSHOT][3 * i + c] = d->f[IO_FIELD_V_FULL][3 * i + c] =
              d->f[IO_FIELD_A_HYDRO][3 * i + c] = 0;
  }
  s->n = n;
  s->id = d->id;
  s->time = 0.375;
  test_params(&s->params, dim);
  s->params.box[0] = 2, s->params.box[1] = 3, s->params.box[2] = 4;
  io_units_default(&s->units);
  d->params[0] = (struct io_param){.name = "kernel", .type = IO_PARAM_STRING,
                                   .text = "cubic_spline"};
  d->params[1] = (struct io_param){.name = "eta", .type = IO_PARAM_DOUBLE, .count = 1,
                                   .d = {1.2348}};
  d->params[2] = (struct io_param){.name = "box", .type = IO_PARAM_DOUBLE, .count = 3,
                                   .d = {2, 3, 4}};
  d->params[3] = (struct io_param){.name = "TimeIntegration:steps", .type = IO_PARAM_INT,
                                   .count = 1, .i = {INT64_MAX}};
  s->parameters = d->params;
  s->nparameters = 4;
  s->dt = 0.0625;
  s->integrator = "bins";
  s->tick = ((int64_t)1 << 56) + 12;
  s->time_begin = 0.125;
  s->time_end = 0.625;
}

/** @brief Free the arrays of @p d. */
static void snap_free(struct snap_data *d) {
  free(d->id);
  for (int k = 0; k < IO_FIELD_COUNT; k++) free(d->f[k]);
}

/** @brief Read a double attribute (@p n values) of object @p obj in @p file. */
static int get_attr(hid_t file, const char *obj, const char *name, double *out, size_t n) {
  hid_t a = H5Aopen_by_name(file, obj, name, H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) return -1;
  hid_t sp = H5Aget_space(a);
  int rank = H5Sget_simple_extent_ndims(sp);
  hssize_t np = H5Sget_simple_extent_npoints(sp);
  int rc = (rank == 1 && np == (hssize_t)n && H5Aread(a, H5T_NATIVE_DOUBLE, out) >= 0) ? 0 : -2;
  H5Sclose(sp);
  H5Aclose(a);
  return rc;
}

/** @brief Read a string attribute into @p out. */
static int get_attr_s(hid_t file, const char *obj, const char *name, char *out, size_t len) {
  hid_t a = H5Aopen_by_name(file, obj, name, H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) return -1;
  hid_t ty = H5Aget_type(a);
  size_t sz = H5Tget_size(ty);
  int rc = -2;
  if (H5Tget_class(ty) == H5T_STRING && !H5Tis_variable_str(ty) && sz < len) {
    memset(out, 0, len);
    rc = H5Aread(a, ty, out) >= 0 ? 0 : -3;
  }
  H5Tclose(ty);
  H5Aclose(a);
  return rc;
}

/** @brief Read a dataset of @p count doubles. */
static int get_dataset(hid_t file, const char *name, double *out) {
  hid_t d = H5Dopen2(file, name, H5P_DEFAULT);
  if (d < 0) return -1;
  int rc = H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out) >= 0 ? 0 : -2;
  H5Dclose(d);
  return rc;
}

/** @brief A snapshot reads back (as ICs and field by field) with SWIFT's attributes. */
static void test_snapshot_roundtrip(void) {
  struct snap_data d;
  struct io_snapshot s;
  const size_t n = 40;
  snap_make(&d, &s, n, 2);
  s.units.length = 3.08567758e21;
  s.units.time = 3.15576e16;
  const char *p = tpath("snapshot_0000.hdf5");
  char msg[512] = "";
  int rc = io_write_snapshot(p, &s, msg, sizeof msg);
  CHECK(rc == REFSPH_OK, "snapshot write failed: %s", msg);
  CHECK(ics_open_objects() == 0, "snapshot write left HDF5 objects open");
  CHECK(!exists(tpath("snapshot_0000.hdf5.tmp")), "temporary file left after a write");

  /* As initial conditions: a snapshot restarts a run. */
  struct io_ics ics;
  rc = io_read_ics(p, &ics, msg, sizeof msg);
  CHECK(rc == REFSPH_OK, "snapshot does not read as ICs: %s", msg);
  if (rc == REFSPH_OK) {
    CHECK(ics.n == n && ics.dim == 2 && ics.box[1] == 3 && ics.has_time && ics.time == 0.375,
          "snapshot header read back wrong");
    CHECK(ics.has_units && ics.units.length == s.units.length, "snapshot units read back wrong");
    int bad = 0;
    for (size_t i = 0; i < n; i++) {
      bad |= ics.id[i] != d.id[i] || ics.m[i] != d.f[IO_FIELD_M][i] ||
             ics.h[i] != d.f[IO_FIELD_H][i] || ics.u[i] != d.f[IO_FIELD_U][i];
      for (int k = 0; k < 3; k++)
        bad |= ics.x[3 * i + k] != d.f[IO_FIELD_X][3 * i + k] ||
               ics.v[3 * i + k] != d.f[IO_FIELD_V_SNAPSHOT][3 * i + k];
    }
    CHECK(!bad, "snapshot arrays read back wrong (ICs take Velocities)");
    /* A restart file: the whole state, v from PredictedVelocities. */
    CHECK(io_is_restart(p) && ics.restart, "snapshot is not a restart file");
    CHECK(ics.integrator == REFSPH_INTEGRATOR_BINS && ics.tick == s.tick &&
              ics.time_begin == 0.125 && ics.time_end == 0.625 && ics.dt == s.dt,
          "restart header read back wrong");
    size_t nt;
    const struct io_field *t = io_field_table(&nt);
    for (size_t k = 0; k < nt; k++) {
      CHECK((ics.field[k] != NULL) == io_is_restart_row((int)k), "restart row %zu", k);
      if (ics.field[k] == NULL) continue;
      bad = 0;
      for (size_t i = 0; i < n * (size_t)t[k].components; i++) bad |= ics.field[k][i] != d.f[k][i];
      CHECK(!bad, "restart field %s read back wrong", t[k].field);
    }
  }
  io_ics_clean(&ics);

  /* Field by field, with the attributes swiftsimio reads. */
  hid_t file = H5Fopen(p, H5F_ACC_RDONLY, H5P_DEFAULT);
  CHECK(file >= 0, "cannot reopen the snapshot");
  if (file < 0) goto out;
  size_t nt;
  const struct io_field *t = io_field_table(&nt);
  double *buf = malloc(3 * n * sizeof *buf);
  for (size_t k = 0; k < nt; k++) {
    char dname[96];
    snprintf(dname, sizeof dname, "/PartType0/%s", t[k].dataset);
    CHECK(get_dataset(file, dname, buf) == 0, "%s: cannot read", dname);
    int bad = 0;
    for (size_t i = 0; i < n * (size_t)t[k].components; i++) {
      double want = k == IO_FIELD_ID ? (double)d.id[i]
                    : k == IO_FIELD_ENTROPY
                        ? (s.params.gamma - 1) * d.f[IO_FIELD_U][i] *
                              pow(d.f[IO_FIELD_RHO][i], 1 - s.params.gamma)
                        : d.f[k][i];
      bad |= buf[i] != want;
    }
    CHECK(!bad, "%s: values differ", dname);
    double e[5], want[5], v;
    io_field_exponents(&t[k], s.params.gamma, want);
    static const char *en[5] = {"U_M exponent", "U_L exponent", "U_t exponent", "U_I exponent",
                                "U_T exponent"};
    double factor = pow(s.units.length, want[1]) * pow(s.units.time, want[2]);
    for (int u = 0; u < 5; u++)
      CHECK(get_attr(file, dname, en[u], &e[u], 1) == 0 && e[u] == want[u],
            "%s: %s missing, not a 1-element array, or wrong", dname, en[u]);
    CHECK(get_attr(file, dname, "a-scale exponent", &v, 1) == 0 && v == 0, "%s: a-scale", dname);
    CHECK(get_attr(file, dname, "h-scale exponent", &v, 1) == 0 && v == 0, "%s: h-scale", dname);
    CHECK(get_attr(file, dname, "Conversion factor to CGS (not including cosmological corrections)",
                   &v, 1) == 0 && fabs(v - factor) <= 1e-12 * factor,
          "%s: conversion factor %g, want %g", dname, v, factor);
    char str[256];
    CHECK(get_attr_s(file, dname, "Description", str, sizeof str) == 0 &&
              strcmp(str, t[k].description) == 0,
          "%s: Description", dname);
    CHECK(get_attr_s(file, dname, "Expression for physical CGS units", str, sizeof str) == 0 &&
              strstr(str, " [ ") != NULL,
          "%s: Expression for physical CGS units", dname);
    CHECK(get_attr_s(file, dname, "Lossy compression filter", str, sizeof str) == 0,
          "%s: Lossy compression filter", dname);
  }
  free(buf);
  double hv[7];
  char str[64];
  CHECK(get_attr(file, "/Header", "Time", hv, 1) == 0 && hv[0] == 0.375, "Header Time");
  CHECK(get_attr(file, "/Header", "Dimension", hv, 1) == 0 && hv[0] == 2, "Header Dimension");
  CHECK(get_attr(file, "/Header", "BoxSize", hv, 3) == 0 && hv[2] == 4, "Header BoxSize");
  CHECK(get_attr(file, "/Header", "Redshift", hv, 1) == 0 && hv[0] == 0, "Header Redshift");
  CHECK(get_attr(file, "/Header", "Scale-factor", hv, 1) == 0 && hv[0] == 1, "Scale-factor");
  CHECK(get_attr(file, "/Header", "NumPart_ThisFile", hv, 7) == 0 && hv[0] == n && hv[1] == 0,
        "Header NumPart_ThisFile");
  CHECK(get_attr(file, "/Header", "NumPart_Total", hv, 7) == 0 && hv[0] == n, "NumPart_Total");
  CHECK(get_attr(file, "/Header", "NumPart_Total_HighWord", hv, 7) == 0 && hv[0] == 0,
        "NumPart_Total_HighWord");
  CHECK(get_attr(file, "/Header", "MassTable", hv, 7) == 0, "Header MassTable");
  CHECK(get_attr(file, "/Header", "Flag_Entropy_ICs", hv, 7) == 0 && hv[0] == 0,
        "Header Flag_Entropy_ICs");
  CHECK(get_attr(file, "/Header", "NumFilesPerSnapshot", hv, 1) == 0 && hv[0] == 1,
        "Header NumFilesPerSnapshot");
  CHECK(get_attr_s(file, "/Header", "Code", str, sizeof str) == 0 && strcmp(str, "refsph") == 0,
        "Header Code");
  CHECK(get_attr_s(file, "/Header", "OutputType", str, sizeof str) == 0 &&
            strcmp(str, "FullVolume") == 0,
        "Header OutputType");
  CHECK(get_attr_s(file, "/Header", "OutputPrecision", str, sizeof str) == 0 &&
            strcmp(str, "float64") == 0,
        "Header OutputPrecision");
  static const char *un[5] = {"Unit mass in cgs (U_M)", "Unit length in cgs (U_L)",
                              "Unit time in cgs (U_t)", "Unit current in cgs (U_I)",
                              "Unit temperature in cgs (U_T)"};
  for (int u = 0; u < 5; u++) {
    CHECK(get_attr(file, "/Units", un[u], hv, 1) == 0, "/Units %s", un[u]);
    CHECK(get_attr(file, "/InternalCodeUnits", un[u], hv, 1) == 0, "/InternalCodeUnits %s",
          un[u]);
  }
  CHECK(get_attr(file, "/Cosmology", "Cosmological run", hv, 1) == 0 && hv[0] == 0, "Cosmology");
  static const char *hs[] = {"Adiabatic index", "Dimension", "Kernel eta", "Kernel gamma",
                             "CFL parameter", "Alpha viscosity", "Beta viscosity"};
  for (size_t k = 0; k < sizeof hs / sizeof hs[0]; k++)
    CHECK(get_attr(file, "/HydroScheme", hs[k], hv, 1) == 0, "HydroScheme %s", hs[k]);
  CHECK(get_attr(file, "/HydroScheme", "Kernel gamma", hv, 1) == 0 &&
            fabs(hv[0] - sqrt(98.0 / 31.0)) < 1e-15,
        "Kernel gamma of the 2D cubic spline");
  CHECK(get_attr_s(file, "/HydroScheme", "Kernel function", str, sizeof str) == 0,
        "HydroScheme Kernel function");
  CHECK(get_attr_s(file, "/HydroScheme", "Scheme", str, sizeof str) == 0, "HydroScheme Scheme");
  CHECK(get_attr_s(file, "/Parameters", "kernel", str, sizeof str) == 0 &&
            strcmp(str, "cubic_spline") == 0,
        "Parameters kernel");
  CHECK(get_attr(file, "/Parameters", "eta", hv, 1) == 0 && hv[0] == 1.2348, "Parameters eta");
  CHECK(get_attr(file, "/Parameters", "box", hv, 3) == 0 && hv[2] == 4, "Parameters box");
  {
    long long big = 0;
    hid_t a = H5Aopen_by_name(file, "/Parameters", "TimeIntegration:steps", H5P_DEFAULT,
                              H5P_DEFAULT);
    CHECK(a >= 0 && H5Aread(a, H5T_NATIVE_LLONG, &big) >= 0 && big == INT64_MAX,
          "Parameters with a colon, int64 exactly");
    if (a >= 0) H5Aclose(a);
  }
  CHECK(get_attr(file, "/Header", "TimeStep", hv, 1) == 0 && hv[0] == 0.0625, "Header TimeStep");
  CHECK(get_attr(file, "/Header", "ErrorCode", hv, 1) == 0 && hv[0] == 0, "Header ErrorCode");
  CHECK(get_attr_s(file, "/PartType0/Densities", "Expression for physical CGS units", str,
                   sizeof str) == 0 &&
            strcmp(str, "3.40368e-65 [ g cm^-3 ]") == 0,
        "Expression for physical CGS units of Densities: '%s'", str);
  CHECK(get_attr_s(file, "/PartType0/ParticleIDs", "Expression for physical CGS units", str,
                   sizeof str) == 0 &&
            strcmp(str, "1.00000e+00 [ - ]") == 0,
        "Expression for physical CGS units of ParticleIDs: '%s'", str);
  {
    hid_t d = H5Dopen2(file, "/PartType0/ParticleIDs", H5P_DEFAULT);
    hid_t ty = d >= 0 ? H5Dget_type(d) : H5I_INVALID_HID;
    CHECK(ty >= 0 && H5Tget_class(ty) == H5T_INTEGER && H5Tget_sign(ty) == H5T_SGN_NONE &&
              H5Tget_size(ty) == 8,
          "ParticleIDs not unsigned 64-bit");
    if (ty >= 0) H5Tclose(ty);
    if (d >= 0) H5Dclose(d);
  }
  H5Fclose(file);

  /* Equal inputs give identical bytes (no time stamps in the file). */
  const char *p2 = tpath("snapshot_copy.hdf5");
  CHECK(io_write_snapshot(p2, &s, msg, sizeof msg) == REFSPH_OK, "second write: %s", msg);
  size_t l1 = 0, l2 = 0;
  unsigned char *b1 = slurp(p, &l1), *b2 = slurp(p2, &l2);
  CHECK(b1 && b2 && l1 == l2 && memcmp(b1, b2, l1) == 0, "two writes differ (%zu, %zu bytes)",
        l1, l2);
  free(b1);
  free(b2);

  /* A given entropy array is written as is. */
  double *ent = calloc(n, sizeof *ent);
  for (size_t i = 0; i < n; i++) ent[i] = (double)i;
  s.field[IO_FIELD_ENTROPY] = ent;
  CHECK(io_write_snapshot(p2, &s, msg, sizeof msg) == REFSPH_OK, "write with entropies: %s", msg);
  file = H5Fopen(p2, H5F_ACC_RDONLY, H5P_DEFAULT);
  double *eb = calloc(n, sizeof *eb);
  CHECK(file >= 0 && get_dataset(file, "/PartType0/Entropies", eb) == 0 && eb[7] == 7.0,
        "given entropies not written");
  if (file >= 0) H5Fclose(file);
  free(eb);
  free(ent);
out:
  CHECK(ics_open_objects() == 0, "snapshot checks left HDF5 objects open");
  snap_free(&d);
}

/** @brief Storage size of dataset @p name if it is floating point, else 0. */
static size_t float_size(hid_t file, const char *name) {
  hid_t d = H5Dopen2(file, name, H5P_DEFAULT);
  hid_t ty = d >= 0 ? H5Dget_type(d) : H5I_INVALID_HID;
  const size_t size = ty >= 0 && H5Tget_class(ty) == H5T_FLOAT ? H5Tget_size(ty) : 0;
  if (ty >= 0) H5Tclose(ty);
  if (d >= 0) H5Dclose(d);
  return size;
}

/**
 * @brief IO_PRECISION_FLOAT32 (refsph --output-precision float32): every floating-point
 * dataset but Coordinates is float32, each value the double rounded to nearest; ids,
 * bins and attributes unchanged; not a restart file, but initial conditions.
 */
static void test_snapshot_float32(void) {
  struct snap_data d;
  struct io_snapshot s;
  const size_t n = 40;
  snap_make(&d, &s, n, 3);
  for (size_t i = 0; i < n; i++) d.f[IO_FIELD_RHO][i] = 1.0 / 3.0 + (double)i;  /* inexact */
  s.precision = IO_PRECISION_FLOAT32;
  const char *p = tpath("snapshot_float32.hdf5");
  char msg[512] = "", str[64];
  CHECK(io_write_snapshot(p, &s, msg, sizeof msg) == REFSPH_OK, "float32 write: %s", msg);
  hid_t file = H5Fopen(p, H5F_ACC_RDONLY, H5P_DEFAULT);
  CHECK(file >= 0, "cannot reopen the float32 snapshot");
  if (file < 0) goto out;
  size_t nt;
  const struct io_field *t = io_field_table(&nt);
  double *buf = malloc(3 * n * sizeof *buf);
  for (size_t k = 0; k < nt; k++) {
    char dname[96];
    snprintf(dname, sizeof dname, "/PartType0/%s", t[k].dataset);
    const size_t want_size = t[k].type != IO_TYPE_DOUBLE ? 0 : k == IO_FIELD_X ? 8 : 4;
    CHECK(float_size(file, dname) == want_size, "%s: stored as %zu-byte floats, want %zu",
          dname, float_size(file, dname), want_size);
    CHECK(get_dataset(file, dname, buf) == 0, "%s: cannot read", dname);
    int bad = 0;
    for (size_t i = 0; i < n * (size_t)t[k].components; i++) {
      double want = k == IO_FIELD_ID ? (double)d.id[i]
                    : k == IO_FIELD_ENTROPY
                        ? (s.params.gamma - 1) * d.f[IO_FIELD_U][i] *
                              pow(d.f[IO_FIELD_RHO][i], 1 - s.params.gamma)
                        : d.f[k][i];
      if (want_size == 4) want = (double)(float)want;
      bad |= buf[i] != want;
    }
    CHECK(!bad, "%s: values are not the doubles rounded to float32", dname);
  }
  free(buf);
  double hv[3];
  CHECK(get_attr_s(file, "/Header", "OutputPrecision", str, sizeof str) == 0 &&
            strcmp(str, "float32") == 0,
        "Header OutputPrecision of a float32 snapshot");
  CHECK(get_attr(file, "/Header", "BoxSize", hv, 3) == 0 && hv[2] == 4 &&
            get_attr(file, "/Header", "TimeStep", hv, 1) == 0 && hv[0] == 0.0625,
        "float32 snapshot header attributes");
  H5Fclose(file);
  CHECK(!io_is_restart(p), "a float32 snapshot is a restart file");
  struct io_ics ics;
  CHECK(io_read_ics(p, &ics, msg, sizeof msg) == REFSPH_OK, "float32 snapshot as ICs: %s", msg);
  int bad = ics.restart != 0 || ics.n != n || ics.time != 0.375;
  for (size_t i = 0; !bad && i < n; i++)
    bad = ics.x[3 * i] != d.f[IO_FIELD_X][3 * i] ||
          ics.m[i] != (double)(float)d.f[IO_FIELD_M][i] ||
          ics.v[3 * i] != (double)(float)d.f[IO_FIELD_V_SNAPSHOT][3 * i];
  CHECK(!bad, "float32 snapshot read back as ICs wrong (or as a restart)");
  io_ics_clean(&ics);
  s.precision = 7;
  CHECK(io_write_snapshot(tpath("bad_precision.hdf5"), &s, msg, sizeof msg) == REFSPH_EINVAL &&
            strstr(msg, "precision") && !exists(tpath("bad_precision.hdf5")),
        "bad precision: %s", msg);
out:
  CHECK(ics_open_objects() == 0, "float32 checks left HDF5 objects open");
  snap_free(&d);
}

/** @brief Failed writes leave no temporary file and never touch the final name. */
static void test_snapshot_atomic(void) {
  struct snap_data d;
  struct io_snapshot s;
  char msg[512];
  snap_make(&d, &s, 2000, 3);

  /* A bad description: nothing is created. */
  const char *p = tpath("invalid.hdf5");
  s.field[IO_FIELD_RHO] = NULL;
  msg[0] = '\0';
  CHECK(io_write_snapshot(p, &s, msg, sizeof msg) == REFSPH_EINVAL && strstr(msg, "rho"),
        "NULL field: %s", msg);
  CHECK(!exists(p) && !exists(tpath("invalid.hdf5.tmp")), "NULL field created a file");
  s.field[IO_FIELD_RHO] = d.f[IO_FIELD_RHO];
  s.n = 0;
  CHECK(io_write_snapshot(p, &s, msg, sizeof msg) == REFSPH_EINVAL && strstr(msg, "N = 0"),
        "N = 0: %s", msg);
  s.n = d.n;
  CHECK(io_write_snapshot(NULL, &s, msg, sizeof msg) == REFSPH_EINVAL, "NULL path");
  CHECK(io_write_snapshot(p, NULL, msg, sizeof msg) == REFSPH_EINVAL, "NULL snapshot");

  /* A directory that does not exist. */
  p = tpath("no/such/dir/snap.hdf5");
  msg[0] = '\0';
  CHECK(io_write_snapshot(p, &s, msg, sizeof msg) == REFSPH_EIO && strstr(msg, "snap.hdf5"),
        "missing directory: %s", msg);

  /* The final name is taken by a non-empty directory: rename fails after a full write. */
  p = tpath("taken.hdf5");
  mkdir(p, 0755);
  spit(tpath("taken.hdf5/inside"), "x", 1);
  msg[0] = '\0';
  CHECK(io_write_snapshot(p, &s, msg, sizeof msg) == REFSPH_EIO && strstr(msg, "rename"),
        "rename failure: %s", msg);
  CHECK(!exists(tpath("taken.hdf5.tmp")), "rename failure left the temporary file");
  CHECK(exists(tpath("taken.hdf5/inside")), "rename failure touched the final name");

  /* The disk fills up in the middle of the write (file size limit, in a child). */
  const char *finals[2] = {tpath("full_new.hdf5"), tpath("full_old.hdf5")};
  struct snap_data d_old;
  struct io_snapshot s_old;
  snap_make(&d_old, &s_old, 3, 3);
  CHECK(io_write_snapshot(finals[1], &s_old, msg, sizeof msg) == REFSPH_OK, "old snapshot");
  size_t old_len = 0;
  unsigned char *old = slurp(finals[1], &old_len);
  for (int k = 0; k < 2; k++) {
    fflush(NULL);
    pid_t pid = fork();
    if (pid == 0) {
      signal(SIGXFSZ, SIG_IGN);
      struct rlimit rl = {16384, 16384};
      setrlimit(RLIMIT_FSIZE, &rl);
      char m[512] = "";
      int rc = io_write_snapshot(finals[k], &s, m, sizeof m);
      _exit(rc == REFSPH_EIO && m[0] != '\0' ? 0 : 10 + rc);
    }
    int status = 0;
    waitpid(pid, &status, 0);
    CHECK(WIFEXITED(status) && WEXITSTATUS(status) == 0,
          "disk full (%s): child status %d (want EIO with a message)", finals[k], status);
    char tmp[600];
    snprintf(tmp, sizeof tmp, "%s.tmp", finals[k]);
    CHECK(!exists(tmp), "disk full left %s", tmp);
  }
  CHECK(!exists(finals[0]), "disk full created a partial final file");
  size_t now_len = 0;
  unsigned char *now = slurp(finals[1], &now_len);
  CHECK(old && now && old_len == now_len && memcmp(old, now, old_len) == 0,
        "disk full changed the previous snapshot");
  free(old);
  free(now);
  /* And a successful write replaces it, leaving no temporary file. */
  CHECK(io_write_snapshot(finals[1], &s, msg, sizeof msg) == REFSPH_OK, "replace: %s", msg);
  struct io_ics ics;
  CHECK(io_read_ics(finals[1], &ics, msg, sizeof msg) == REFSPH_OK && ics.n == d.n,
        "replaced snapshot: %s", msg);
  io_ics_clean(&ics);
  char tmp[600];
  snprintf(tmp, sizeof tmp, "%s.tmp", finals[1]);
  CHECK(!exists(tmp), "replace left %s", tmp);
  CHECK(ics_open_objects() == 0, "atomic tests left HDF5 objects open");
  snap_free(&d_old);
  snap_free(&d);
}

/** @brief The names table is complete and consistent. */
static void test_table(void) {
  /* docs/conventions.md's particle fields, plus the derived entropy. */
  static const char *known[] = {"id", "x", "v", "m", "h", "u", "rho", "rho_dh", "wcount",
                                "wcount_dh", "div_v", "rot_v", "pressure", "soundspeed",
                                "f_gradh", "balsara", "a_hydro", "u_dt", "h_dt", "v_sig",
                                "entropy", "v_full", "u_full", "time_bin", "v_snapshot"};
  size_t nt = 0;
  const struct io_field *t = io_field_table(&nt);
  CHECK(nt == IO_FIELD_COUNT && nt == sizeof known / sizeof known[0], "table has %zu rows", nt);
  for (size_t k = 0; k < nt; k++) {
    CHECK(t[k].field && t[k].dataset && t[k].description && t[k].description[0],
          "row %zu has a NULL entry", k);
    CHECK(t[k].ic_dataset == NULL || k <= IO_FIELD_ID, "row %zu: unexpected IC name", k);
    CHECK(k > IO_FIELD_ID || t[k].ic_dataset != NULL, "row %zu: IC name missing", k);
    if (!t[k].field || !t[k].dataset) continue;
    int found = 0;
    for (size_t j = 0; j < nt; j++) found += strcmp(t[k].field, known[j]) == 0;
    CHECK(found == 1, "row %zu: unknown field %s", k, t[k].field);
    CHECK(t[k].components == 1 || t[k].components == 3, "row %zu: components", k);
    for (size_t j = 0; j < k; j++)
      CHECK(strcmp(t[j].dataset, t[k].dataset) && strcmp(t[j].field, t[k].field),
            "rows %zu and %zu repeat a name", j, k);
  }
  CHECK(strcmp(t[IO_FIELD_X].dataset, "Coordinates") == 0 && t[IO_FIELD_X].components == 3 &&
            strcmp(t[IO_FIELD_H].dataset, "SmoothingLengths") == 0 &&
            strcmp(t[IO_FIELD_ID].dataset, "ParticleIDs") == 0,
        "table rows out of enum order");
  double e[5];
  io_field_exponents(&t[IO_FIELD_ENTROPY], 5.0 / 3.0, e);
  CHECK(fabs(e[0] + 2.0 / 3.0) < 1e-15 && fabs(e[1] - 4.0) < 1e-15 && e[2] == -2,
        "entropy exponents at gamma = 5/3: %g %g %g", e[0], e[1], e[2]);
  io_field_exponents(&t[IO_FIELD_RHO], 5.0 / 3.0, e);
  CHECK(e[0] == 1 && e[1] == -3 && e[2] == 0, "density exponents");
  /* The restart rows (formats.md §2): v is PredictedVelocities in a snapshot and
   * Velocities in ICs; a snapshot's Velocities is the written-only v_snapshot. */
  CHECK(strcmp(t[IO_FIELD_V].dataset, "PredictedVelocities") == 0 &&
            strcmp(t[IO_FIELD_V].ic_dataset, "Velocities") == 0 &&
            strcmp(t[IO_FIELD_V_SNAPSHOT].dataset, "Velocities") == 0 &&
            strcmp(t[IO_FIELD_TIME_BIN].dataset, "TimeBins") == 0 &&
            t[IO_FIELD_TIME_BIN].type == IO_TYPE_INT8 && t[IO_FIELD_ID].type == IO_TYPE_ID,
        "restart rows");
  for (size_t k = 0; k < nt; k++)
    CHECK(t[k].type == IO_TYPE_DOUBLE || k == IO_FIELD_ID || k == IO_FIELD_TIME_BIN,
          "row %zu: type", k);
  CHECK(!io_is_restart_row(IO_FIELD_ENTROPY) && !io_is_restart_row(IO_FIELD_V_SNAPSHOT) &&
            !io_is_restart_row(IO_FIELD_X) && io_is_restart_row(IO_FIELD_V) &&
            io_is_restart_row(IO_FIELD_TIME_BIN) && io_is_restart_row(IO_FIELD_V_FULL),
        "restart row selection");
}

/** @brief A restart file with a bad time bin or time line is refused, naming it. */
static void test_restart_bad(void) {
  struct snap_data d;
  struct io_snapshot s;
  const size_t n = 12;
  snap_make(&d, &s, n, 1);
  d.f[IO_FIELD_TIME_BIN][5] = 60;
  const char *p = tpath("bad_bin.hdf5");
  char msg[512] = "";
  CHECK(io_write_snapshot(p, &s, msg, sizeof msg) == REFSPH_OK, "write: %s", msg);
  struct io_ics ics;
  CHECK(io_is_restart(p), "not a restart file");
  CHECK(io_read_ics(p, &ics, msg, sizeof msg) == REFSPH_EINVAL &&
            strstr(msg, "time_bin of particle") && strstr(msg, "TimeBins"),
        "a time bin of 60 read: %s", msg);
  d.f[IO_FIELD_TIME_BIN][5] = 3;
  s.time_end = s.time_begin;
  CHECK(io_write_snapshot(p, &s, msg, sizeof msg) == REFSPH_OK, "write: %s", msg);
  CHECK(io_read_ics(p, &ics, msg, sizeof msg) == REFSPH_EINVAL && strstr(msg, "TimeLineEnd"),
        "an empty time line read: %s", msg);
  s.time_end = 1.0;
  d.f[IO_FIELD_TIME_BIN][5] = 2.5;
  CHECK(io_write_snapshot(p, &s, msg, sizeof msg) == REFSPH_EINVAL && strstr(msg, "time_bin"),
        "a time bin of 2.5 written: %s", msg);
  CHECK(!io_is_restart(tpath("no_such_file.hdf5")), "a missing file is a restart file");
  snap_free(&d);
}

int main(void) {
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL);
  const char *base = getenv("TMPDIR");
  snprintf(tmpdir, sizeof tmpdir, "%s/test_io_XXXXXX", base && base[0] ? base : "/tmp");
  if (mkdtemp(tmpdir) == NULL) {
    fprintf(stderr, "FAIL test_io: cannot create a temporary directory: %s\n", strerror(errno));
    return 1;
  }
  test_table();
  test_read_valid();
  test_read_bad_files();
  test_read_bad_content();
  test_snapshot_roundtrip();
  test_snapshot_float32();
  test_snapshot_atomic();
  test_restart_bad();
  nftw(tmpdir, rm_cb, 16, FTW_DEPTH | FTW_PHYS);
  if (failures) {
    fprintf(stderr, "test_io: %d of %d checks failed\n", failures, checks);
    return 1;
  }
  printf("test_io: all %d checks passed\n", checks);
  return 0;
}
