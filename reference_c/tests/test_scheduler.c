/**
 * @file test_scheduler.c
 * @brief From the task dump of real steps (3D, both modes, 2 and 8 threads, with and
 * without chaos; under TSan 2 threads without chaos and 8 with it): every task of a
 * run runs once, no task starts before all its dependencies end, and no two tasks that
 * write related cells (the same cell, or an ancestor/descendant) overlap in time.
 * Also: every task type has a name.
 */
#include <stdlib.h>
#include <string.h>

#include "engine.h"
#include "test_util.h"

/** @brief Whether the task of a record writes cell @p c (or a related cell). */
static int writes_related(const struct refsph_engine *e, const struct refsph_task_record *a,
                          const struct refsph_task_record *b) {
  const int ca[2] = {a->ci, a->cj}, cb[2] = {b->ci, b->cj};
  for (int i = 0; i < 2; i++)
    for (int j = 0; j < 2; j++)
      if (ca[i] >= 0 && cb[j] >= 0 && cell_related(e->s.cells, ca[i], cb[j])) return 1;
  return 0;
}

/** @brief Order records by start time (qsort). */
static int by_tic(const void *pa, const void *pb) {
  const struct refsph_task_record *a = pa, *b = pb;
  return (a->tic > b->tic) - (a->tic < b->tic);
}

/** @brief Run a few steps with the dump on and check the last one. */
static void run(int mode, int threads, int chaos) {
  char what[96];
  snprintf(what, sizeof what, "%s, %d threads, chaos %d", mode ? "deterministic" : "symmetric",
           threads, chaos);
  const double box[3] = {1, 1, 1};
  const int nper[3] = {16, 8, 8};
  struct test_ics ics;
  if (test_make_ics(&ics, test_kind_sod, 3, box, nper, 0.2, 11) != 0) return;
  struct refsph_params p;
  refsph_params_default(&p);
  p.integrator = REFSPH_INTEGRATOR_GLOBAL; /* this test is of the global step */
  p.mode = mode;
  p.threads = threads;
  p.chaos = chaos;
  p.chaos_seed = 99;
  p.max_parts_per_cell = 8; /* deep trees, task cells on several levels */
  p.task_dump = 1;
  struct refsph_engine *e = test_engine(&p, &ics);
  test_ics_free(&ics);
  if (e == NULL) return;
  CHECK(refsph_engine_initialise(e) == REFSPH_OK, "%s: initialise: %s", what, refsph_errmsg(e));
  int depth_max = 0;
  for (int k = 0; k < e->s.ntcells; k++)
    if (e->s.cells[e->s.tcells[k]].depth > depth_max) depth_max = e->s.cells[e->s.tcells[k]].depth;
  CHECK(depth_max > 0, "%s: all task cells are top cells (no hierarchy tested)", what);
  for (int step = 0; step < 3; step++) {
    CHECK(refsph_engine_step(e, 0.0) == REFSPH_OK, "%s: step: %s", what, refsph_errmsg(e));
    struct refsph_step_stats st;
    refsph_engine_stats(e, &st);
    const size_t nrec = refsph_engine_task_dump_count(e);
    struct refsph_task_record *rec = malloc(nrec * sizeof *rec);
    refsph_engine_task_dump(e, rec, nrec);
    CHECK((int)nrec == st.ntasks, "%s: %zu records for %d tasks", what, nrec, st.ntasks);
    /* Split the records into runs (a force rerun after a rebuild repeats task ids). */
    const int ntasks = e->sched.ntasks;
    double *tic = malloc((size_t)ntasks * sizeof *tic), *toc = malloc((size_t)ntasks * sizeof *toc);
    int *seen = calloc((size_t)ntasks, sizeof *seen);
    size_t run_start = 0;
    if (st.rebuilt) {
      /* Only the last run's records match the current graph. */
      for (size_t r = 1; r < nrec; r++)
        if (rec[r].task_id <= rec[r - 1].task_id) run_start = r;
    }
    for (size_t r = run_start; r < nrec; r++) {
      const int t = rec[r].task_id;
      CHECK(t >= 0 && t < ntasks && !seen[t], "%s: task %d recorded twice in one run", what, t);
      if (t < 0 || t >= ntasks) continue;
      seen[t]++;
      tic[t] = rec[r].tic;
      toc[t] = rec[r].toc;
      CHECK(rec[r].toc >= rec[r].tic && rec[r].thread >= 0 && rec[r].thread < threads,
            "%s: record of task %d has bad times or thread", what, t);
      CHECK(refsph_task_type_name(rec[r].type) != NULL, "%s: unnamed task type %d", what,
            rec[r].type);
    }
    size_t ndeps = 0;
    refsph_engine_task_graph(e, NULL, &ndeps);
    int *deps = malloc(2 * ndeps * sizeof *deps);
    refsph_engine_task_graph(e, deps, &ndeps);
    int bad_deps = 0;
    for (size_t d = 0; d < ndeps; d++) {
      const int a = deps[2 * d], b = deps[2 * d + 1];
      if (seen[a] && seen[b] && tic[b] < toc[a]) bad_deps++;
      CHECK(a < b, "%s: dependency %d -> %d goes backwards", what, a, b);
    }
    CHECK(bad_deps == 0, "%s step %d: %d tasks started before a dependency ended", what, step,
          bad_deps);
    /* Conflicts: tasks writing related cells never overlap. */
    int overlaps = 0;
    /* Sweep in start order: only tasks starting before r ends can overlap it. */
    const size_t nr = nrec - run_start;
    struct refsph_task_record *sorted = malloc(nr * sizeof *sorted);
    memcpy(sorted, rec + run_start, nr * sizeof *sorted);
    qsort(sorted, nr, sizeof *sorted, by_tic);
    for (size_t r = 0; r < nr; r++)
      for (size_t q = r + 1; q < nr && sorted[q].tic < sorted[r].toc; q++) {
        const struct refsph_task_record *ra = &sorted[r], *rb = &sorted[q];
        if (writes_related(e, ra, rb)) {
          if (overlaps++ < 3)
            fprintf(stderr, "%s: tasks %d (%s %d,%d) and %d (%s %d,%d) overlap\n", what,
                    ra->task_id, refsph_task_type_name(ra->type), ra->ci, ra->cj, rb->task_id,
                    refsph_task_type_name(rb->type), rb->ci, rb->cj);
        }
      }
    free(sorted);
    if (step == 0 && threads == 2 && !chaos)
      printf("%s: %zu tasks per step, %d task cells, task cell depth up to %d\n", what, nrec,
             e->s.ntcells, depth_max);
    CHECK(overlaps == 0, "%s step %d: %d pairs of conflicting tasks overlapped", what, step,
          overlaps);
    CHECK(st.sched_overhead >= 0.0 && st.tasked > 0.0 && st.wall >= st.tasked,
          "%s: implausible timings", what);
    free(deps);
    free(tic);
    free(toc);
    free(seen);
    free(rec);
  }
  refsph_engine_destroy(e);
}

int main(void) {
  CHECK(refsph_task_type_count() == task_type_count, "task type count");
  for (int t = 0; t < refsph_task_type_count(); t++)
    CHECK(refsph_task_type_name(t) != NULL, "task type %d has no name", t);
  for (int t = 0; t < task_subtype_count; t++)
    CHECK(task_subtype_names[t] != NULL, "task subtype %d has no name", t);
  CHECK(refsph_task_type_name(-1) == NULL && refsph_task_type_name(task_type_count) == NULL,
        "out-of-range type names");
  const int threads[2] = {2, 8};
  for (int mode = 0; mode < 2; mode++)
    for (int ti = 0; ti < 2; ti++)
      for (int chaos = 0; chaos < 2; chaos++)
        /* Under TSan (test_util.h): 2 threads without chaos, 8 with it. */
        if (!TEST_UNDER_TSAN || chaos == ti) run(mode, threads[ti], chaos);
  return test_finish("test_scheduler");
}
