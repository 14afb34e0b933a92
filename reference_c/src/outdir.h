/**
 * @file outdir.h
 * @brief refsph's output directory: created on demand, locked against a second
 * writer, refused when it holds another run's series (unless overwritten), with a
 * manifest beside the snapshots (docs/conventions.md "Output directories"; the rules
 * and names are those of jaxsph/simulate.py).
 */
#ifndef REFSPH_OUTDIR_H
#define REFSPH_OUTDIR_H

#include <hdf5.h>

/** Length of the message buffers the functions below fill. */
#define OUTDIR_MSG_LEN 1024

/** The run manifest and the lock file of an output directory (jaxsph/simulate.py
 * MANIFEST and LOCK: the same names and rules, docs/conventions.md "Output directories"). */
#define MANIFEST "manifest.hdf5"
#define LOCK ".jaxsph.lock"

/** An output directory owned by this run. */
struct outdir {
  char lock[4096];     /*!< path of the lock file */
  char manifest[4096]; /*!< path of the manifest */
  int held;            /*!< the lock file is ours */
};

/**
 * @brief Make @p dir ours: create it, take the lock, refuse another run's series unless
 * @p overwrite (which removes it), and remove stale temporary files.
 * @return 0, or -1 with @p msg (OUTDIR_MSG_LEN chars) set
 */
int outdir_prepare(struct outdir *od, const char *dir, int overwrite, char *msg);
/** @brief Remove the lock file if it is ours. */
void outdir_release(struct outdir *od);
/** @brief Write a string attribute @p name = @p value on @p obj. @return 0 or -1. */
int outdir_attr_text(hid_t obj, const char *name, const char *value);
/** @brief Write @p count numbers (native type @p type) as attribute @p name on @p obj. */
int outdir_attr_num(hid_t obj, const char *name, hid_t type, const void *values,
                    hsize_t count);

#endif /* REFSPH_OUTDIR_H */
