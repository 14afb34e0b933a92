/**
 * @file refsph_ics.c
 * @brief read_ics_guarded of refsph_ics.h: the child process that reads the initial
 * conditions, the pipe that brings them back.
 */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L
#endif

#include "refsph_ics.h"

#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "outdir.h"

/** Length of the message sent back (main.c's buffers). */
#define MSG_LEN OUTDIR_MSG_LEN

/** @brief Write all @p len bytes of @p buf to @p fd. @return 1, or 0 on failure. */
static int write_all(int fd, const void *buf, size_t len) {
  const char *p = buf;
  while (len > 0) {
    const ssize_t k = write(fd, p, len);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return 0;
    p += k;
    len -= (size_t)k;
  }
  return 1;
}

/** @brief Read exactly @p len bytes from @p fd into @p buf. @return 1, or 0 on failure. */
static int read_all(int fd, void *buf, size_t len) {
  char *p = buf;
  while (len > 0) {
    const ssize_t k = read(fd, p, len);
    if (k < 0 && errno == EINTR) continue;
    if (k <= 0) return 0;
    p += k;
    len -= (size_t)k;
  }
  return 1;
}

/** The arrays of struct io_ics, with the bytes per particle of each. */
#define ICS_ARRAYS(ics)                                                                     \
  {{(void **)&(ics)->id, sizeof(int64_t)}, {(void **)&(ics)->x, 3 * sizeof(double)},        \
   {(void **)&(ics)->v, 3 * sizeof(double)}, {(void **)&(ics)->m, sizeof(double)},          \
   {(void **)&(ics)->h, sizeof(double)}, {(void **)&(ics)->u, sizeof(double)}}

/** @brief In a child process: read the ICs and send status, message and arrays to @p fd. */
static void send_ics(int fd, const char *path) {
  struct io_ics c;
  char m[MSG_LEN] = "";
  const int status = io_read_ics(path, &c, m, sizeof m);
  int ok = write_all(fd, &status, sizeof status) && write_all(fd, m, sizeof m);
  if (ok && status == REFSPH_OK) {
    struct { void **a; size_t size; } arrays[] = ICS_ARRAYS(&c);
    ok = write_all(fd, &c, sizeof c);
    for (size_t k = 0; ok && k < sizeof arrays / sizeof arrays[0]; k++)
      ok = write_all(fd, *arrays[k].a, c.n * arrays[k].size);
    const struct io_field *t = io_field_table(NULL);
    for (int k = 0; ok && c.restart && k < IO_FIELD_COUNT; k++)
      if (io_is_restart_row(k))
        ok = write_all(fd, c.field[k], c.n * (size_t)t[k].components * sizeof(double));
  }
  _exit(ok ? 0 : 1);
}

/** @brief In this process: receive what send_ics sent. @return 1, or 0 if it broke off. */
static int receive_ics(int fd, struct io_ics *ics, int *status, char *m) {
  if (!read_all(fd, status, sizeof *status) || !read_all(fd, m, MSG_LEN)) return 0;
  m[MSG_LEN - 1] = '\0';
  if (*status != REFSPH_OK) return 1;
  if (!read_all(fd, ics, sizeof *ics)) return 0;
  struct { void **a; size_t size; } arrays[] = ICS_ARRAYS(ics);
  const size_t count = sizeof arrays / sizeof arrays[0];
  for (size_t k = 0; k < count; k++) *arrays[k].a = NULL;
  for (int k = 0; k < IO_FIELD_COUNT; k++) ics->field[k] = NULL; /* the child's pointers */
  int ok = 1;
  for (size_t k = 0; ok && k < count; k++) {
    *arrays[k].a = malloc(ics->n * arrays[k].size);
    ok = *arrays[k].a != NULL && read_all(fd, *arrays[k].a, ics->n * arrays[k].size);
  }
  const struct io_field *t = io_field_table(NULL);
  for (int k = 0; ok && ics->restart && k < IO_FIELD_COUNT; k++) {
    if (!io_is_restart_row(k)) continue;
    const size_t bytes = ics->n * (size_t)t[k].components * sizeof(double);
    ics->field[k] = malloc(bytes);
    ok = ics->field[k] != NULL && read_all(fd, ics->field[k], bytes);
  }
  if (!ok) io_ics_clean(ics);
  return ok;
}

int read_ics_guarded(const char *path, struct io_ics *ics, char *msg, size_t len) {
  int fds[2];
  if (pipe(fds) != 0) return io_read_ics(path, ics, msg, len);
  fflush(NULL);
  const pid_t pid = fork();
  if (pid < 0) {
    close(fds[0]);
    close(fds[1]);
    return io_read_ics(path, ics, msg, len);
  }
  if (pid == 0) {
    close(fds[0]);
    send_ics(fds[1], path);
  }
  close(fds[1]);
  int status = REFSPH_EIO, st = 0;
  char m[MSG_LEN];
  const int ok = receive_ics(fds[0], ics, &status, m);
  close(fds[0]);
  while (waitpid(pid, &st, 0) < 0 && errno == EINTR) continue;
  if (!ok) {
    if (WIFSIGNALED(st))
      snprintf(msg, len, "%.900s: the HDF5 library crashed reading it (signal %d): the "
               "file is corrupted", path, WTERMSIG(st));
    else
      snprintf(msg, len, "%.900s: could not be read (the reading process stopped)", path);
    return REFSPH_EIO;
  }
  if (status != REFSPH_OK) snprintf(msg, len, "%s", m);
  return status;
}

