/**
 * @file outdir.c
 * @brief refsph's output directory: lock file, series check, --overwrite, and the
 * attribute writers of the manifest (outdir.h).
 */
#include "outdir.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/** @brief Create directory @p path and its parents (like mkdir -p). @return 0 or -1. */
static int make_dirs(const char *path, char *msg) {
  char buf[1024];
  if (snprintf(buf, sizeof buf, "%s", path) >= (int)sizeof buf)
    return snprintf(msg, OUTDIR_MSG_LEN, "--out %.100s...: path too long", path), -1;
  for (char *p = buf + 1;; p++) {
    const int end = *p == '\0';
    if (*p == '/' || end) {
      *p = '\0';
      struct stat st;
      if (mkdir(buf, 0777) != 0 && errno != EEXIST)
        return snprintf(msg, OUTDIR_MSG_LEN, "cannot create directory %.512s: %.200s", buf,
                        strerror(errno)),
               -1;
      if (stat(buf, &st) != 0 || !S_ISDIR(st.st_mode))
        return snprintf(msg, OUTDIR_MSG_LEN, "--out %.400s: %.400s is not a directory", path, buf), -1;
      if (end) return 0;
      *p = '/';
    }
  }
}

/** @brief Whether @p name is `snapshot_<digits>.hdf5`. */
static int is_snapshot_name(const char *name) {
  const char *p = name + strlen("snapshot_");
  if (strncmp(name, "snapshot_", strlen("snapshot_")) != 0 || *p < '0' || *p > '9') return 0;
  while (*p >= '0' && *p <= '9') p++;
  return strcmp(p, ".hdf5") == 0;
}

/** @brief Whether @p name ends with @p suffix. */
static int ends_with(const char *name, const char *suffix) {
  const size_t n = strlen(name), k = strlen(suffix);
  return n >= k && strcmp(name + n - k, suffix) == 0;
}

/** @brief Whether @p name is a temporary file of an interrupted write (either engine's). */
static int is_stale_name(const char *name) {
  return (strncmp(name, ".snapshot_", 10) == 0 && ends_with(name, ".tmp")) ||
         (strncmp(name, "snapshot_", 9) == 0 && ends_with(name, ".hdf5.tmp")) ||
         (strncmp(name, "." MANIFEST ".", strlen(MANIFEST) + 2) == 0 && ends_with(name, ".tmp")) ||
         strcmp(name, MANIFEST ".tmp") == 0;
}

/** @brief Take the lock file of @p dir (a stale one, whose process is gone, is taken over). */
static int take_lock(struct outdir *od, const char *dir, char *msg) {
  char host[256] = "";
  if (gethostname(host, sizeof host - 1) != 0) snprintf(host, sizeof host, "unknown");
  for (int attempt = 0; attempt < 2; attempt++) {
    int fd = open(od->lock, O_CREAT | O_EXCL | O_WRONLY, 0644);
    if (fd >= 0) {
      char text[320];
      const int len = snprintf(text, sizeof text, "%ld %s\n", (long)getpid(), host);
      const int ok = write(fd, text, (size_t)len) == len;
      close(fd);
      od->held = 1;
      if (!ok)
        return snprintf(msg, OUTDIR_MSG_LEN, "--out %.400s: cannot write the lock file %.400s", dir,
                        od->lock),
               -1;
      return 0;
    }
    if (errno != EEXIST)
      return snprintf(msg, OUTDIR_MSG_LEN, "--out %.400s: cannot create the lock file %.400s: %.100s",
                      dir, od->lock, strerror(errno)),
             -1;
    long pid = -1;
    char other[256] = "?";
    FILE *fp = fopen(od->lock, "r");
    if (fp != NULL) {
      if (fscanf(fp, "%ld %255s", &pid, other) < 1) pid = -1;
      fclose(fp);
    }
    if (pid > 0 && strcmp(other, host) == 0 && kill((pid_t)pid, 0) != 0 && errno == ESRCH) {
      unlink(od->lock); /* stale: its process is gone */
      continue;
    }
    return snprintf(msg, OUTDIR_MSG_LEN, "--out %.400s: another run (pid %ld on %.100s) is writing into "
                    "this directory (lock file %.300s); wait for it, or remove the lock file if "
                    "that run is gone", dir, pid, other, od->lock),
           -1;
  }
  return snprintf(msg, OUTDIR_MSG_LEN, "--out %.400s: cannot take the lock file %.400s", dir, od->lock),
         -1;
}

/** @brief Remove the lock file if it is ours. */
void outdir_release(struct outdir *od) {
  if (od->held) unlink(od->lock);
  od->held = 0;
}

/**
 * @brief Make @p dir ours: create it, take the lock, refuse another run's series unless
 * @p overwrite (which removes it), and remove stale temporary files.
 * @return 0, or -1 with @p msg set
 */
int outdir_prepare(struct outdir *od, const char *dir, int overwrite, char *msg) {
  memset(od, 0, sizeof *od);
  if (make_dirs(dir, msg)) return -1;
  if (snprintf(od->lock, sizeof od->lock, "%s/%s", dir, LOCK) >= (int)sizeof od->lock ||
      snprintf(od->manifest, sizeof od->manifest, "%s/%s", dir, MANIFEST) >=
          (int)sizeof od->manifest)
    return snprintf(msg, OUTDIR_MSG_LEN, "--out %.100s...: path too long", dir), -1;
  if (take_lock(od, dir, msg)) return -1;
  for (int pass = 0; pass < 2; pass++) { /* 0: count the series; 1: remove */
    DIR *d = opendir(dir);
    if (d == NULL) {
      outdir_release(od);
      return snprintf(msg, OUTDIR_MSG_LEN, "--out %.400s: cannot list it: %.200s", dir, strerror(errno)),
             -1;
    }
    long snaps = 0, manifest = 0;
    struct dirent *e;
    while ((e = readdir(d)) != NULL) {
      const int series = is_snapshot_name(e->d_name) || strcmp(e->d_name, MANIFEST) == 0;
      snaps += is_snapshot_name(e->d_name);
      manifest += strcmp(e->d_name, MANIFEST) == 0;
      if (pass == 1 && (series || is_stale_name(e->d_name))) {
        char path[8192];
        snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
        if (unlink(path) != 0 && errno != ENOENT) {
          closedir(d);
          outdir_release(od);
          return snprintf(msg, OUTDIR_MSG_LEN, "--out %.400s: cannot remove %.300s: %.100s", dir,
                          e->d_name, strerror(errno)),
                 -1;
        }
      }
    }
    closedir(d);
    if (pass == 0 && (snaps || manifest) && !overwrite) {
      outdir_release(od);
      return snprintf(msg, OUTDIR_MSG_LEN, "--out %.400s: holds another run's series (%ld snapshot(s)%s); "
                      "give --overwrite to replace it, or another directory", dir, snaps,
                      manifest ? " and a manifest" : ""),
             -1;
    }
  }
  return 0;
}

/** @brief Write a string attribute @p name = @p value on @p obj. @return 0 or -1. */
int outdir_attr_text(hid_t obj, const char *name, const char *value) {
  hid_t ty = H5Tcopy(H5T_C_S1), sp = H5Screate(H5S_SCALAR);
  int rc = -1;
  if (ty >= 0 && sp >= 0 && H5Tset_size(ty, strlen(value) > 0 ? strlen(value) : 1) >= 0) {
    hid_t a = H5Acreate2(obj, name, ty, sp, H5P_DEFAULT, H5P_DEFAULT);
    if (a >= 0) {
      rc = H5Awrite(a, ty, value[0] ? value : " ") < 0 ? -1 : 0;
      H5Aclose(a);
    }
  }
  if (ty >= 0) H5Tclose(ty);
  if (sp >= 0) H5Sclose(sp);
  return rc;
}

/** @brief Write @p count numbers (native type @p type) as attribute @p name on @p obj. */
int outdir_attr_num(hid_t obj, const char *name, hid_t type, const void *values,
                       hsize_t count) {
  hid_t sp = count == 1 ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, &count, NULL);
  int rc = -1;
  if (sp >= 0) {
    hid_t a = H5Acreate2(obj, name, type, sp, H5P_DEFAULT, H5P_DEFAULT);
    if (a >= 0) {
      rc = H5Awrite(a, type, values) < 0 ? -1 : 0;
      H5Aclose(a);
    }
    H5Sclose(sp);
  }
  return rc;
}
