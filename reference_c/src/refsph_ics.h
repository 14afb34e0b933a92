/**
 * @file refsph_ics.h
 * @brief The `refsph` program's reading of its initial conditions (refsph_ics.c):
 * io_read_ics in a child process, so that a corrupted file cannot crash the run.
 */
#ifndef REFSPH_ICS_H
#define REFSPH_ICS_H

#include <stddef.h>

#include "io.h"

/**
 * @brief io_read_ics in a child process, the result sent back through a pipe.
 *
 * A corrupted file can make libhdf5 corrupt its own heap (fuzz_io.c keeps such an
 * input), which the C library cannot report and which aborts the process at some
 * later allocation. Reading in a child keeps that out of this process: the child
 * sends the status, the message and the arrays and exits; if it dies first, the file
 * gets a one-line message and exit 2, never a crash of refsph.
 *
 * @param msg,len receive the message on failure (@p len at least OUTDIR_MSG_LEN)
 * @return what io_read_ics returns (REFSPH_EIO if the child died)
 */
int read_ics_guarded(const char *path, struct io_ics *ics, char *msg, size_t len);

#endif /* REFSPH_ICS_H */
