/**
 * @file fuzz_io.c
 * @brief Fuzz-style test of io_read_ics: random files and mutated valid IC files.
 *
 * Classes of input (fixed seed, so CI runs are reproducible):
 *   random      random bytes, half of them behind the HDF5 signature
 *   flip        1-16 random bits/bytes of a valid file flipped
 *   burst       a random run of up to 64 bytes of a valid file overwritten
 *   truncate    a valid file cut at a random length
 *   structure   a valid file rewritten with 1-3 random changes: datasets deleted or
 *               renamed, shapes and row counts changed, types changed (float32,
 *               integers, big-endian, strings), header and unit attributes changed,
 *               NaN/inf/negative values, duplicate ids
 *
 * Where flips and bursts go (FUZZ_IO_REGION): by default anywhere in the file:
 * the superblock, the object headers, B-trees and heaps, and the raw data of the six
 * datasets. There libhdf5 (1.10.8) itself is not robust under ASan: corrupted
 * attribute messages give heap-buffer-overflow and use-after-free in
 * H5O__msg_iterate_real (via H5Aexists), failed object-header decodes leak from the
 * metadata cache (H5C_protect, from H5Gopen2/H5Dopen2), and corrupted sizes ask for
 * multi-terabyte allocations; such reports have only libhdf5 frames above the H5*
 * call, so they say nothing about the reader. They are suppressed, not avoided, by
 * two narrow, commented suppression files beside this one (fuzz_io_asan.supp:
 * reports of interceptors called from libhdf5; fuzz_io_lsan.supp: leaks of memory
 * libhdf5 allocated), which __asan_default_options and __lsan_default_options below
 * load, with allocator_may_return_null=1 so that a huge request fails as it does
 * without ASan. FUZZ_IO_REGION=raw corrupts the datasets' raw data only,
 * FUZZ_IO_REGION=superblock the superblock (first 96 bytes) only, any other value
 * both (the default before issue 19).
 *
 * Known: with seed 20240611 the plain build survives the default 120 inputs per
 * class anywhere; some later corrupted object headers (e.g. flip 329 of 400) make
 * libhdf5 corrupt its own heap and glibc abort ("corrupted double-linked list")
 * inside H5Aexists. That is a libhdf5 bug no reader can catch in-process, so refsph
 * reads its initial conditions in a child process (refsph_ics.c read_ics_guarded) and
 * exits 2 on such a file.
 *
 * Each input is read in a forked child (with an alarm against hangs), which checks
 * that the reader returns REFSPH_OK with sane arrays, or an error code with a
 * non-empty one-line message, and that no HDF5 handle is left open. The parent fails
 * if any child fails, crashes or hangs, and keeps the input that did it.
 *
 * Environment: FUZZ_IO_SEED (default 20240611), FUZZ_IO_ITERS (per class, default 120),
 * FUZZ_IO_REGION (raw, superblock, anywhere), FUZZ_IO_NOFORK=1 to read in-process.
 */
#define _XOPEN_SOURCE 700

#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <hdf5.h>

#include "io.h"
#include "io_test_ics.h"

/**
 * @brief @p prefix, this file's directory (from __FILE__), @p name and @p suffix into
 * @p buf. No libc calls and no instrumentation: it runs inside the sanitizer's start-up,
 * before its shadow memory exists.
 */
#define FUZZ_NO_SANITIZE __attribute__((no_sanitize_address))
FUZZ_NO_SANITIZE static const char *beside_this_file(char *buf, size_t len, const char *prefix,
                                    const char *name, const char *suffix) {
  const char *file = __FILE__;
  size_t dlen = 0, n = 0;
  for (size_t k = 0; file[k]; k++)
    if (file[k] == '/') dlen = k + 1;
  for (const char *p = prefix; *p && n + 1 < len; p++) buf[n++] = *p;
  for (size_t k = 0; k < dlen && n + 1 < len; k++) buf[n++] = file[k];
  for (const char *p = name; *p && n + 1 < len; p++) buf[n++] = *p;
  for (const char *p = suffix; *p && n + 1 < len; p++) buf[n++] = *p;
  buf[n] = '\0';
  return buf;
}

/* Sanitizer defaults (read before main when built with -fsanitize=address; unused
 * otherwise): the suppression files of the file comment. ASAN_OPTIONS and
 * LSAN_OPTIONS from the environment still apply on top. */
const char *__asan_default_options(void);
const char *__lsan_default_options(void);
FUZZ_NO_SANITIZE const char *__asan_default_options(void) {
  static char buf[1024];
  return beside_this_file(buf, sizeof buf, "suppressions=", "fuzz_io_asan.supp",
                          ":allocator_may_return_null=1");
}
FUZZ_NO_SANITIZE const char *__lsan_default_options(void) {
  static char buf[1024];
  return beside_this_file(buf, sizeof buf, "suppressions=", "fuzz_io_lsan.supp", "");
}

/** Exit code of a child whose checks failed (others are crashes or sanitizer reports). */
#define CHILD_CHECK_FAILED 3
/** Seconds a child may take before it counts as a hang. */
#define CHILD_TIMEOUT 20

/** xorshift64* random stream. */
static uint64_t rng_state;
static uint64_t rng_next(void) {
  rng_state ^= rng_state >> 12;
  rng_state ^= rng_state << 25;
  rng_state ^= rng_state >> 27;
  return rng_state * 0x2545F4914F6CDD1DULL;
}
/** @brief Uniform integer in [0, n). */
static size_t rng_below(size_t n) { return n ? (size_t)(rng_next() % n) : 0; }

enum fuzz_class { F_RANDOM, F_FLIP, F_BURST, F_TRUNCATE, F_STRUCTURE, F_NCLASS };
static const char *class_names[F_NCLASS] = {"random", "flip", "burst", "truncate",
                                            "structure"};

/** Byte ranges of the base file that flips and bursts may touch. */
struct region {
  size_t start, len;
};
static struct region regions[16];
static size_t nregions;
static size_t regions_total;

/** @brief A random offset inside the regions. */
static size_t region_offset(void) {
  size_t r = rng_below(regions_total);
  for (size_t k = 0; k < nregions; k++) {
    if (r < regions[k].len) return regions[k].start + r;
    r -= regions[k].len;
  }
  return 0;
}

/** @brief Add the raw data of every /PartType0 dataset of @p path to the regions. */
static int find_raw_regions(const char *path) {
  static const char *names[ICS_NDS] = {"ParticleIDs", "Coordinates", "Velocities",
                                       "Masses", "SmoothingLength", "InternalEnergy"};
  hid_t file = H5Fopen(path, H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file < 0) return -1;
  for (int k = 0; k < ICS_NDS; k++) {
    char name[64];
    snprintf(name, sizeof name, "/PartType0/%s", names[k]);
    hid_t d = H5Dopen2(file, name, H5P_DEFAULT);
    haddr_t off = d >= 0 ? H5Dget_offset(d) : HADDR_UNDEF;
    hsize_t sz = d >= 0 ? H5Dget_storage_size(d) : 0;
    if (d >= 0) H5Dclose(d);
    if (off == HADDR_UNDEF || sz == 0) {
      H5Fclose(file);
      return -1;
    }
    regions[nregions++] = (struct region){(size_t)off, (size_t)sz};
    regions_total += (size_t)sz;
  }
  H5Fclose(file);
  return 0;
}

/** Outcomes per class: OK, EINVAL, EIO, ENOMEM, failed. */
static int outcomes[F_NCLASS][5];

/** @brief Column of outcomes[] for a reader status. */
static int outcome_column(int rc) {
  return rc == REFSPH_OK ? 0 : rc == REFSPH_EINVAL ? 1 : rc == REFSPH_EIO ? 2 : 3;
}

/** @brief Write @p len bytes to @p path. @return 0 or -1. */
static int spit(const char *path, const void *buf, size_t len) {
  FILE *fp = fopen(path, "wb");
  if (fp == NULL) return -1;
  size_t w = fwrite(buf, 1, len, fp);
  return (fclose(fp) == 0 && w == len) ? 0 : -1;
}

/** @brief Read a whole file. */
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

/**
 * @brief The child's side: read @p path and check the result.
 * @return 0 (OK or a proper error), CHILD_CHECK_FAILED otherwise; *rc_out gets the code
 */
static int read_and_check(const char *path, int *rc_out) {
  struct io_ics ics;
  char msg[512];
  memset(msg, 0x55, sizeof msg);
  msg[sizeof msg - 1] = '\0';
  int rc = io_read_ics(path, &ics, msg, sizeof msg);
  *rc_out = rc;
  int ok = 1;
  if (rc == REFSPH_OK) {
    ok = ics.n > 0 && ics.id && ics.x && ics.v && ics.m && ics.h && ics.u && ics.dim >= 1 &&
         ics.dim <= 3;
    for (size_t i = 0; ok && i < ics.n; i++)
      ok = isfinite(ics.m[i]) && ics.m[i] > 0 && isfinite(ics.h[i]) && ics.h[i] > 0 &&
           isfinite(ics.u[i]) && ics.u[i] >= 0 && isfinite(ics.x[3 * i]) &&
           isfinite(ics.v[3 * i + 2]);
    if (!ok) fprintf(stderr, "fuzz_io: OK returned with bad arrays\n");
  } else {
    ok = (rc == REFSPH_EINVAL || rc == REFSPH_EIO || rc == REFSPH_ENOMEM) && msg[0] != '\0' &&
         msg[0] != 0x55 && strchr(msg, '\n') == NULL && ics.n == 0 && ics.x == NULL;
    if (!ok) fprintf(stderr, "fuzz_io: bad error result %d, message '%.200s'\n", rc, msg);
  }
  io_ics_clean(&ics);
  ssize_t open_objects = ics_open_objects();
  if (open_objects != 0) {
    fprintf(stderr, "fuzz_io: %zd HDF5 objects left open (rc %d: %s)\n", open_objects, rc, msg);
    ok = 0;
  }
  return ok ? 0 : CHILD_CHECK_FAILED;
}

/**
 * @brief Read @p path in a child and record the outcome.
 * @return 0 if the reader behaved, 1 otherwise (the input is kept for reproduction)
 */
static int run_case(const char *path, int cls, int iter) {
  int rc = -1;
  if (getenv("FUZZ_IO_NOFORK")) {
    int st = read_and_check(path, &rc);
    outcomes[cls][st ? 4 : outcome_column(rc)]++;
    return st != 0;
  }
  int pipefd[2];
  if (pipe(pipefd) != 0) return 1;
  fflush(NULL);
  pid_t pid = fork();
  if (pid < 0) return 1;
  if (pid == 0) {
    close(pipefd[0]);
    alarm(CHILD_TIMEOUT);
    int st = read_and_check(path, &rc);
    if (write(pipefd[1], &rc, sizeof rc) != (ssize_t)sizeof rc) st = CHILD_CHECK_FAILED;
    close(pipefd[1]);
    exit(st); /* exit, not _exit: LeakSanitizer checks the child */
  }
  close(pipefd[1]);
  int got = (int)read(pipefd[0], &rc, sizeof rc);
  close(pipefd[0]);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) continue;
  const int good = WIFEXITED(status) && WEXITSTATUS(status) == 0 && got == (int)sizeof rc;
  if (good) {
    outcomes[cls][outcome_column(rc)]++;
    return 0;
  }
  outcomes[cls][4]++;
  char keep[64];
  snprintf(keep, sizeof keep, "fuzz_io_fail_%s_%d.hdf5", class_names[cls], iter);
  size_t len = 0;
  unsigned char *buf = slurp(path, &len);
  if (buf) spit(keep, buf, len);
  free(buf);
  if (WIFSIGNALED(status))
    fprintf(stderr, "FAIL fuzz_io: %s iteration %d: reader killed by signal %d%s (input kept "
            "as %s)\n", class_names[cls], iter, WTERMSIG(status),
            WTERMSIG(status) == SIGALRM ? " (hang)" : "", keep);
  else
    fprintf(stderr, "FAIL fuzz_io: %s iteration %d: child exit %d (%s; input kept as %s)\n",
            class_names[cls], iter, WEXITSTATUS(status),
            WEXITSTATUS(status) == CHILD_CHECK_FAILED ? "check failed" : "crash or sanitizer",
            keep);
  return 1;
}

/** @brief One of eight numeric file types (HDF5's type names are not constants). */
static hid_t pick_type(size_t k) {
  switch (k) {
    case 0: return H5T_IEEE_F32LE;
    case 1: return H5T_IEEE_F64BE;
    case 2: return H5T_STD_I32LE;
    case 3: return H5T_STD_U8LE;
    case 4: return H5T_STD_I64BE;
    case 5: return H5T_STD_U64LE;
    case 6: return H5T_IEEE_F32BE;
    default: return H5T_STD_I16LE;
  }
}

/** @brief Apply one random structural change to @p f. */
static void mutate_structure(struct ics_file *f) {
  struct ics_dataset *d = &f->ds[rng_below(ICS_NDS)];
  static const char *other_names[] = {"Mass", "Coordinate", "SmoothingLengths",
                                      "InternalEnergies", "ParticleIds", "x"};
  const size_t i = rng_below(f->n);
  switch (rng_below(22)) {
    case 0: d->omit = 1; break;
    case 1: d->name = other_names[rng_below(6)]; break;
    case 2: d->rows = rng_below(f->n + 2); break;
    case 3: d->rank = 3 - d->rank; break;
    case 4: d->cols = rng_below(5); break;
    case 5: d->filetype = pick_type(rng_below(8)); break;
    case 6: d->as_string = 1; break;
    case 7: f->omit_header = 1; break;
    case 8: f->omit_parttype0 = 1; break;
    case 9: f->nbox = (int)rng_below(4); break;
    case 10: f->box[rng_below(3)] = rng_below(2) ? -1.0 : (rng_below(2) ? NAN : 0.0); break;
    case 11: f->dim = (int)rng_below(5); break;
    case 12: f->numpart_len = (int)rng_below(8); break;
    case 13: f->numpart[rng_below(7)] = (long long)rng_below(3 * f->n); break;
    case 14: f->flag_entropy = (int)rng_below(3) - 1; break;
    case 15: f->nfiles = (int)rng_below(3); break;
    case 16: f->write_units = !f->write_units, f->omit_unit = (int)rng_below(6); break;
    case 17: f->units[rng_below(5)] = rng_below(2) ? 0.0 : INFINITY; break;
    case 18: {
      double *fields[5] = {f->x, f->v, f->m, f->h, f->u};
      const size_t ncomp[5] = {3, 3, 1, 1, 1};
      const size_t k = rng_below(5);
      static const double bad[4] = {NAN, INFINITY, -1.0, 0.0};
      fields[k][i * ncomp[k] + rng_below(ncomp[k])] = bad[rng_below(4)];
      break;
    }
    case 19: f->id[i] = f->id[rng_below(f->n)]; break;
    case 20: f->id[i] = rng_next(); break;
    case 21: f->write_time = 1, f->time = rng_below(2) ? NAN : 1.5; break;
  }
}

int main(void) {
  const char *seed_env = getenv("FUZZ_IO_SEED"), *iters_env = getenv("FUZZ_IO_ITERS");
  rng_state = seed_env ? strtoull(seed_env, NULL, 10) : 20240611ULL;
  if (rng_state == 0) rng_state = 1;
  const int iters = iters_env ? atoi(iters_env) : 120;
  H5Eset_auto2(H5E_DEFAULT, NULL, NULL);

  char dir[256];
  const char *base_dir = getenv("TMPDIR");
  snprintf(dir, sizeof dir, "%s/fuzz_io_XXXXXX", base_dir && base_dir[0] ? base_dir : "/tmp");
  if (mkdtemp(dir) == NULL) {
    fprintf(stderr, "FAIL fuzz_io: cannot create a temporary directory\n");
    return 1;
  }
  char base_path[300], case_path[300];
  snprintf(base_path, sizeof base_path, "%s/base.hdf5", dir);
  snprintf(case_path, sizeof case_path, "%s/case.hdf5", dir);

  /* The valid file every mutation starts from; it must read back OK. */
  struct ics_file f;
  if (ics_default(&f, 64, 3) != 0 || ics_write(base_path, &f) != 0) {
    fprintf(stderr, "FAIL fuzz_io: cannot write the base file\n");
    return 1;
  }
  ics_free(&f);
  size_t blen = 0;
  unsigned char *base = slurp(base_path, &blen);
  int failed = base == NULL || blen < 512 || run_case(base_path, F_STRUCTURE, -1);
  if (outcomes[F_STRUCTURE][0] != 1) {
    fprintf(stderr, "FAIL fuzz_io: the unmutated base file does not read\n");
    failed = 1;
  }
  outcomes[F_STRUCTURE][0] = 0;
  /* Where flips and bursts go (see the file comment). */
  const char *where = getenv("FUZZ_IO_REGION");
  if (!where || !where[0] || strcmp(where, "anywhere") == 0) {
    regions[nregions++] = (struct region){0, blen};
    regions_total = blen;
  } else if (strcmp(where, "superblock") == 0) {
    regions[nregions++] = (struct region){0, 96};
    regions_total = 96;
  } else {
    if (!(where && strcmp(where, "raw") == 0)) {
      regions[nregions++] = (struct region){0, 96};
      regions_total = 96;
    }
    if (find_raw_regions(base_path) != 0) {
      fprintf(stderr, "FAIL fuzz_io: cannot locate the raw data of the base file\n");
      failed = 1;
    }
  }
  unsigned char *buf = malloc(blen > 8192 ? blen : 8192);
  static const unsigned char signature[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};

  for (int it = 0; buf != NULL && it < iters; it++) {
    /* random: arbitrary bytes, half of them after the HDF5 signature. */
    size_t len = rng_below(4096);
    for (size_t k = 0; k < len; k++) buf[k] = (unsigned char)rng_next();
    if (it % 2 == 0 && len >= 8) memcpy(buf, signature, 8);
    spit(case_path, buf, len);
    failed |= run_case(case_path, F_RANDOM, it);

    /* flip: a few bytes anywhere. */
    memcpy(buf, base, blen);
    for (size_t k = 0, nf = 1 + rng_below(16); k < nf; k++)
      buf[region_offset()] ^= (unsigned char)(1u << rng_below(8)) | (unsigned char)rng_below(2);
    spit(case_path, buf, blen);
    failed |= run_case(case_path, F_FLIP, it);

    /* burst: a run of random bytes. */
    memcpy(buf, base, blen);
    size_t at = region_offset(), run = 1 + rng_below(64);
    for (size_t k = at; k < blen && k < at + run; k++) buf[k] = (unsigned char)rng_next();
    spit(case_path, buf, blen);
    failed |= run_case(case_path, F_BURST, it);

    /* truncate: anywhere, including 0 bytes. */
    spit(case_path, base, rng_below(blen));
    failed |= run_case(case_path, F_TRUNCATE, it);

    /* structure: 1-3 changes to the description, written with the HDF5 API. */
    /* (Some combinations cannot be written, e.g. a rename onto another dataset: redraw.) */
    for (int tries = 0; tries < 20; tries++) {
      if (ics_default(&f, 1 + rng_below(40), 1 + (int)rng_below(3)) != 0) break;
      for (size_t k = 0, nm = 1 + rng_below(3); k < nm; k++) mutate_structure(&f);
      const int written = ics_write(case_path, &f) == 0;
      ics_free(&f);
      if (written) {
        failed |= run_case(case_path, F_STRUCTURE, it);
        break;
      }
    }
  }
  free(buf);
  free(base);
  remove(case_path);
  remove(base_path);
  rmdir(dir);

  printf("fuzz_io: %d iterations per class, seed %s, flips/bursts in %s\n", iters,
         seed_env ? seed_env : "20240611", where && where[0] ? where : "anywhere");
  printf("  %-10s %6s %6s %6s %6s %6s\n", "class", "OK", "EINVAL", "EIO", "ENOMEM", "FAILED");
  for (int c = 0; c < F_NCLASS; c++)
    printf("  %-10s %6d %6d %6d %6d %6d\n", class_names[c], outcomes[c][0], outcomes[c][1],
           outcomes[c][2], outcomes[c][3], outcomes[c][4]);
  if (failed) fprintf(stderr, "FAIL fuzz_io: the reader misbehaved on some inputs (see above)\n");
  return failed ? 1 : 0;
}
