/**
 * @file api_tables.c
 * @brief What a binding of refsph.h reads from the library instead of copying the
 * header: struct layouts (offsetof, sizeof), array lengths, status and subtype
 * names, and the kernel support ratio (jaxsph/engine_c.py; tests/test_layout.py).
 */
#include <stddef.h>
#include <string.h>

#include "kernel.h"
#include "refsph.h"
#include "task.h"

_Static_assert(task_type_count <= REFSPH_MAX_TASK_TYPES,
               "refsph_step_stats.ntasks_by_type has no room for every task type");

/** Status names, by enum refsph_status. */
static const char *const api_status_names[] = {
    [REFSPH_OK] = "OK",         [REFSPH_EINVAL] = "EINVAL",   [REFSPH_ENOMEM] = "ENOMEM",
    [REFSPH_EIO] = "EIO",       [REFSPH_ETHREAD] = "ETHREAD", [REFSPH_ENOCONV] = "ENOCONV",
};
#define API_NSTATUS ((int)(sizeof api_status_names / sizeof api_status_names[0]))

/** One field of a public struct. */
struct api_field {
  const char *strct; /*!< struct name without "struct " */
  const char *field; /*!< field name */
  size_t offset;     /*!< offsetof */
  size_t size;       /*!< sizeof (a whole array for arrays) */
};

#define API_FIELD(s, f) {#s, #f, offsetof(struct s, f), sizeof(((struct s *)0)->f)}
/** Every field of the public structs, each struct's in declaration order. */
static const struct api_field api_fields[] = {
    API_FIELD(refsph_params, dim),
    API_FIELD(refsph_params, box),
    API_FIELD(refsph_params, kernel),
    API_FIELD(refsph_params, eta),
    API_FIELD(refsph_params, h_tolerance),
    API_FIELD(refsph_params, max_h_iterations),
    API_FIELD(refsph_params, h_min),
    API_FIELD(refsph_params, h_max),
    API_FIELD(refsph_params, gamma),
    API_FIELD(refsph_params, alpha),
    API_FIELD(refsph_params, cfl),
    API_FIELD(refsph_params, max_volume_change),
    API_FIELD(refsph_params, dt_max),
    API_FIELD(refsph_params, threads),
    API_FIELD(refsph_params, mode),
    API_FIELD(refsph_params, chaos),
    API_FIELD(refsph_params, chaos_seed),
    API_FIELD(refsph_params, max_parts_per_cell),
    API_FIELD(refsph_params, task_dump),
    API_FIELD(refsph_params, integrator),
    API_FIELD(refsph_params, limiter),
    API_FIELD(refsph_params, dt_min),
    API_FIELD(refsph_task_record, type),
    API_FIELD(refsph_task_record, subtype),
    API_FIELD(refsph_task_record, thread),
    API_FIELD(refsph_task_record, ci),
    API_FIELD(refsph_task_record, cj),
    API_FIELD(refsph_task_record, task_id),
    API_FIELD(refsph_task_record, tic),
    API_FIELD(refsph_task_record, toc),
    API_FIELD(refsph_step_stats, wall),
    API_FIELD(refsph_step_stats, tasked),
    API_FIELD(refsph_step_stats, untasked),
    API_FIELD(refsph_step_stats, sched_overhead),
    API_FIELD(refsph_step_stats, busy),
    API_FIELD(refsph_step_stats, threads),
    API_FIELD(refsph_step_stats, ntasks),
    API_FIELD(refsph_step_stats, ntasks_by_type),
    API_FIELD(refsph_step_stats, rebuilt),
    API_FIELD(refsph_step_stats, h_iterations),
    API_FIELD(refsph_step_stats, nactive),
    API_FIELD(refsph_step_stats, nwoken),
    API_FIELD(refsph_step_stats, bin_min),
    API_FIELD(refsph_step_stats, bin_max),
    API_FIELD(refsph_step_stats, bin_count),
};
#undef API_FIELD
#define API_NFIELDS (sizeof api_fields / sizeof api_fields[0])

/** The public structs and their sizes. */
static const struct {
  const char *name; /*!< struct name without "struct " */
  size_t size;      /*!< sizeof */
} api_structs[] = {
    {"refsph_params", sizeof(struct refsph_params)},
    {"refsph_task_record", sizeof(struct refsph_task_record)},
    {"refsph_step_stats", sizeof(struct refsph_step_stats)},
};

const char *refsph_status_name(int code) {
  return code >= 0 && code < API_NSTATUS ? api_status_names[code] : NULL;
}

int refsph_status_count(void) { return API_NSTATUS; }

int refsph_max_threads(void) { return REFSPH_MAX_THREADS; }

int refsph_max_task_types(void) { return REFSPH_MAX_TASK_TYPES; }

const char *refsph_task_subtype_name(int subtype) {
  return subtype >= 0 && subtype < task_subtype_count ? task_subtype_names[subtype] : NULL;
}

int refsph_task_subtype_count(void) { return task_subtype_count; }

double refsph_kernel_gamma(int kernel, int dim) { return kernel_support(kernel, dim); }

size_t refsph_struct_size(const char *struct_name) {
  if (struct_name == NULL) return 0;
  for (size_t k = 0; k < sizeof api_structs / sizeof api_structs[0]; k++)
    if (strcmp(api_structs[k].name, struct_name) == 0) return api_structs[k].size;
  return 0;
}

int refsph_struct_field(const char *struct_name, size_t index, const char **field,
                        size_t *offset, size_t *size) {
  if (struct_name == NULL) return REFSPH_EINVAL;
  size_t seen = 0;
  for (size_t k = 0; k < API_NFIELDS; k++) {
    if (strcmp(api_fields[k].strct, struct_name) != 0) continue;
    if (seen++ != index) continue;
    if (field) *field = api_fields[k].field;
    if (offset) *offset = api_fields[k].offset;
    if (size) *size = api_fields[k].size;
    return REFSPH_OK;
  }
  return REFSPH_EINVAL;
}
