/**
 * @file engine_fields.c
 * @brief Parameters, input validation (the words of docs/conventions.md "Bad input"
 * and jaxsph/checks.py), and copying fields in and out by creation index.
 */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#include "engine.h"
#include "timeline.h"

/** Axis names of messages. */
static const char *const engine_axis[3] = {"x", "y", "z"};
/** Velocity component names of messages. */
static const char *const engine_vaxis[3] = {"v_x", "v_y", "v_z"};

/** One particle field: name, components, where it lives in struct part. */
struct engine_field {
  const char *name; /*!< conventions.md spelling */
  int comps;        /*!< 1 or 3 */
  size_t offset;    /*!< offsetof(struct part, ...) of the first double (or int) */
  int is_int;       /*!< nonzero: an int member, passed as doubles holding integers */
};

/**
 * The particle fields, in conventions.md order ("id" is handled apart). "v" and "u" are
 * the predicted values the loops read; "v_full", "u_full" the full-step ones.
 */
static const struct engine_field engine_fields[] = {
    {"x", 3, offsetof(struct part, x), 0},
    {"v", 3, offsetof(struct part, v_pred), 0},
    {"m", 1, offsetof(struct part, m), 0},
    {"h", 1, offsetof(struct part, h), 0},
    {"u", 1, offsetof(struct part, u_pred), 0},
    {"rho", 1, offsetof(struct part, density.rho), 0},
    {"rho_dh", 1, offsetof(struct part, density.rho_dh), 0},
    {"wcount", 1, offsetof(struct part, density.wcount), 0},
    {"wcount_dh", 1, offsetof(struct part, density.wcount_dh), 0},
    {"div_v", 1, offsetof(struct part, density.div_v), 0},
    {"rot_v", 3, offsetof(struct part, density.rot_v), 0},
    {"pressure", 1, offsetof(struct part, force.pressure), 0},
    {"soundspeed", 1, offsetof(struct part, force.soundspeed), 0},
    {"f_gradh", 1, offsetof(struct part, force.f_gradh), 0},
    {"balsara", 1, offsetof(struct part, force.balsara), 0},
    {"a_hydro", 3, offsetof(struct part, force.a_hydro), 0},
    {"u_dt", 1, offsetof(struct part, force.u_dt), 0},
    {"h_dt", 1, offsetof(struct part, force.h_dt), 0},
    {"v_sig", 1, offsetof(struct part, force.v_sig), 0},
    {"v_full", 3, offsetof(struct part, v), 0},
    {"u_full", 1, offsetof(struct part, u), 0},
    {"time_bin", 1, offsetof(struct part, time_bin), 1},
};

/** @brief The field called @p name, or NULL. */
static const struct engine_field *engine_find_field(const char *name) {
  if (name == NULL) return NULL;
  for (size_t f = 0; f < sizeof engine_fields / sizeof engine_fields[0]; f++)
    if (strcmp(engine_fields[f].name, name) == 0) return &engine_fields[f];
  return NULL;
}

/**
 * The run-parameter defaults (equations.md §0), the engine's one table of them:
 * refsph_params_default() copies it, bindings read it through that function.
 */
static const struct refsph_params engine_param_defaults = {
    .dim = 3,
    .box = {1.0, 1.0, 1.0},
    .kernel = REFSPH_KERNEL_CUBIC_SPLINE,
    .eta = 1.2348,
    .h_tolerance = 1e-12,
    .max_h_iterations = 50,
    .h_min = 0.0,
    .h_max = INFINITY,
    .gamma = 5.0 / 3.0,
    .alpha = 0.8,
    .cfl = 0.1,
    .max_volume_change = 1.4,
    .dt_max = INFINITY,
    .threads = 1,
    .mode = REFSPH_MODE_SYMMETRIC,
    .chaos = 0,
    .chaos_seed = 0,
    .max_parts_per_cell = 400,
    .task_dump = 0,
    .integrator = REFSPH_INTEGRATOR_BINS,
    .limiter = 1,
    .dt_min = 0.0,
};

void refsph_params_default(struct refsph_params *p) {
  memset(p, 0, sizeof *p);
  *p = engine_param_defaults;
}

int refsph_field_components(const char *name) {
  if (name != NULL && strcmp(name, "id") == 0) return 1;
  const struct engine_field *f = engine_find_field(name);
  return f ? f->comps : 0;
}

int engine_check_params(const struct refsph_params *p, struct error *err) {
  char a[32], b[32], c[32];
  if (p->dim < 1 || p->dim > 3)
    return error_set(err, REFSPH_EINVAL, "dim is %d, must be 1, 2 or 3", p->dim);
  if (p->kernel != REFSPH_KERNEL_CUBIC_SPLINE && p->kernel != REFSPH_KERNEL_WENDLAND_C2)
    return error_set(err, REFSPH_EINVAL,
                     "kernel is %d, must be one of cubic_spline (0), wendland_c2 (1)", p->kernel);
  for (int k = 0; k < 3; k++)
    if (!isfinite(p->box[k]) || !(p->box[k] > 0.0))
      return error_set(err, REFSPH_EINVAL, "box is [%s, %s, %s], must be 3 finite positive sides",
                       error_repr(a, p->box[0]), error_repr(b, p->box[1]),
                       error_repr(c, p->box[2]));
  /* The one table of run-parameter rules, in the order and words of jaxsph.checks.PARAM_RULES
   * (docs/conventions.md "Bad input"): value > low (>= low where inclusive), finite unless
   * inf is allowed. max_h_iterations is an int here, so "an integer" holds by type; floats
   * are shown as Python's repr() shows them ("1.0"), integers as integers. */
  const struct {
    const char *name;
    double val, low;
    int inclusive, inf_ok, is_int;
  } rules[] = {{"eta", p->eta, 0.0, 0, 0, 0},
               {"h_tolerance", p->h_tolerance, 0.0, 0, 0, 0},
               {"max_h_iterations", (double)p->max_h_iterations, 1.0, 1, 0, 1},
               {"h_min", p->h_min, 0.0, 1, 0, 0},
               {"h_max", p->h_max, 0.0, 0, 1, 0},
               {"gamma", p->gamma, 1.0, 0, 0, 0},
               {"alpha", p->alpha, 0.0, 1, 0, 0},
               {"cfl", p->cfl, 0.0, 0, 0, 0},
               {"max_volume_change", p->max_volume_change, 1.0, 0, 0, 0},
               {"dt_max", p->dt_max, 0.0, 0, 1, 0},
               {"dt_min", p->dt_min, 0.0, 1, 0, 0},
               {"limiter", (double)p->limiter, 0.0, 1, 0, 1}};
  for (size_t i = 0; i < sizeof rules / sizeof rules[0]; i++) {
    const double val = rules[i].val;
    if (rules[i].is_int) {
      snprintf(a, sizeof a, "%.0f", val);
      snprintf(b, sizeof b, "%.0f", rules[i].low);
    } else {
      error_repr(a, val);
      error_repr(b, rules[i].low);
    }
    if (!isfinite(val) && !(rules[i].inf_ok && val == INFINITY))
      return error_set(err, REFSPH_EINVAL, "%s is %s, must be finite%s", rules[i].name, a,
                       rules[i].inf_ok ? " (or inf)" : "");
    if (rules[i].inclusive ? !(val >= rules[i].low) : !(val > rules[i].low))
      return error_set(err, REFSPH_EINVAL, "%s is %s, must be %s %s", rules[i].name, a,
                       rules[i].inclusive ? ">=" : ">", b);
  }
  if (p->limiter != 0 && p->limiter != 1)
    return error_set(err, REFSPH_EINVAL, "limiter is %d, must be 0 or 1", p->limiter);
  if (!(p->dt_min <= p->dt_max))
    return error_set(err, REFSPH_EINVAL, "dt_min, dt_max are %s, %s: need dt_min <= dt_max",
                     error_repr(a, p->dt_min), error_repr(b, p->dt_max));
  if (p->integrator != REFSPH_INTEGRATOR_GLOBAL && p->integrator != REFSPH_INTEGRATOR_BINS)
    return error_set(err, REFSPH_EINVAL,
                     "integrator is %d, must be one of global (0), bins (1)", p->integrator);
  if (!(p->h_min < p->h_max))
    return error_set(err, REFSPH_EINVAL, "h_min, h_max are %s, %s: need 0 <= h_min < h_max",
                     error_repr(a, p->h_min), error_repr(b, p->h_max));
  if (p->threads < 1)
    return error_set(err, REFSPH_EINVAL, "threads is %d, must be >= 1", p->threads);
  if (p->threads > REFSPH_MAX_THREADS)
    return error_set(err, REFSPH_EINVAL, "threads is %d, must be <= %d", p->threads,
                     REFSPH_MAX_THREADS);
  if (p->mode != REFSPH_MODE_SYMMETRIC && p->mode != REFSPH_MODE_DETERMINISTIC)
    return error_set(err, REFSPH_EINVAL,
                     "mode is %d, must be one of symmetric (0), deterministic (1)", p->mode);
  if (p->max_parts_per_cell < 1)
    return error_set(err, REFSPH_EINVAL, "max_parts_per_cell is %d, must be >= 1",
                     p->max_parts_per_cell);
  return REFSPH_OK;
}

/** Context of the duplicate-id search. */
struct engine_id_index {
  int64_t id;   /*!< particle id */
  size_t index; /*!< its array index */
};

/** @brief Order by (id, index) (qsort). */
static int engine_cmp_id(const void *pa, const void *pb) {
  const struct engine_id_index *a = pa, *b = pb;
  if (a->id != b->id) return a->id < b->id ? -1 : 1;
  return (a->index > b->index) - (a->index < b->index);
}

/** @brief Report the smallest duplicated id with (up to 4 of) its indices. */
static int engine_check_unique(size_t n, const int64_t *id, struct error *err) {
  struct engine_id_index *s = malloc((n > 0 ? n : 1) * sizeof *s);
  if (s == NULL) return error_set(err, REFSPH_ENOMEM, "out of memory checking %zu ids", n);
  for (size_t i = 0; i < n; i++) {
    s[i].id = id[i];
    s[i].index = i;
  }
  qsort(s, n, sizeof *s, engine_cmp_id);
  int status = REFSPH_OK;
  for (size_t i = 1; i < n; i++) {
    if (s[i].id != s[i - 1].id) continue;
    size_t first = i - 1, last = i;
    while (last + 1 < n && s[last + 1].id == s[first].id) last++;
    char where[160] = "";
    for (size_t q = first; q <= last && q < first + 4; q++) {
      char num[32];
      snprintf(num, sizeof num, "%s%zu", q > first ? ", " : "", s[q].index);
      strncat(where, num, sizeof where - strlen(where) - 1);
    }
    status = error_set(err, REFSPH_EINVAL, "id %lld is used by %zu particles (at indices %s%s), "
                       "ids must be unique", (long long)s[first].id, last - first + 1, where,
                       last - first + 1 > 4 ? ", ..." : "");
    break;
  }
  free(s);
  return status;
}

int engine_check_particles(const struct refsph_params *p, const struct kernel *k, size_t n,
                           const int64_t *id, const double *x, const double *v,
                           const double *m, const double *h, const double *u,
                           struct error *err) {
  char a[32], b[32];
  const int dim = p->dim;
  if (n == 0) return error_set(err, REFSPH_EINVAL, "no particles (N = 0), need at least one");
  const struct {
    const char *name;
    const double *arr;
    int comps;
  } f[5] = {{"x", x, 3}, {"v", v, 3}, {"m", m, 1}, {"h", h, 1}, {"u", u, 1}};
  for (int q = 0; q < 5; q++) {
    if (f[q].arr == NULL) continue;
    for (size_t i = 0; i < n * (size_t)f[q].comps; i++) {
      if (isfinite(f[q].arr[i])) continue;
      const size_t pi = i / (size_t)f[q].comps;
      const int c = (int)(i % (size_t)f[q].comps);
      const char *comp = f[q].comps == 1 ? f[q].name : q == 0 ? engine_axis[c] : engine_vaxis[c];
      return error_set(err, REFSPH_EINVAL, "%s of particle %lld is %s, must be finite", comp,
                       (long long)id[pi], error_fmt(a, f[q].arr[i]));
    }
  }
  const struct {
    const char *name;
    const double *arr;
    int strict;
  } pos[3] = {{"m", m, 1}, {"h", h, 1}, {"u", u, 0}};
  for (int q = 0; q < 3; q++) {
    if (pos[q].arr == NULL) continue;
    for (size_t i = 0; i < n; i++)
      if (pos[q].strict ? !(pos[q].arr[i] > 0.0) : !(pos[q].arr[i] >= 0.0))
        return error_set(err, REFSPH_EINVAL, "%s of particle %lld is %s, must be %s",
                         pos[q].name, (long long)id[i], error_fmt(a, pos[q].arr[i]),
                         pos[q].strict ? "> 0" : ">= 0");
  }
  /* Subnormal m or h: m / h^dim and the forces overflow or lose every digit. */
  for (int q = 0; q < 2; q++) {
    if (pos[q].arr == NULL) continue;
    for (size_t i = 0; i < n; i++)
      if (pos[q].arr[i] < DBL_MIN)
        return error_set(err, REFSPH_EINVAL, "%s of particle %lld is %s, must be >= %s (the "
                         "smallest normal float64)", pos[q].name, (long long)id[i],
                         error_fmt(a, pos[q].arr[i]), error_fmt(b, DBL_MIN));
  }
  for (size_t i = 0; i < n; i++)
    if (id[i] < 0)
      return error_set(err, REFSPH_EINVAL, "id of particle %lld is %lld, must be >= 0",
                       (long long)id[i], (long long)id[i]);
  for (int q = 0; q < 2; q++) {
    const double *arr = q == 0 ? x : v;
    if (arr == NULL) continue;
    for (size_t i = 0; i < n; i++)
      for (int c = dim; c < 3; c++)
        if (arr[3 * i + (size_t)c] != 0.0)
          return error_set(err, REFSPH_EINVAL, "Dimension is %d but particle %lld has %s = %s, "
                           "must be 0", dim, (long long)id[i],
                           q == 0 ? engine_axis[c] : engine_vaxis[c],
                           error_fmt(a, arr[3 * i + (size_t)c]));
  }
  if (x != NULL)
    for (int c = 0; c < dim; c++)
      for (size_t i = 0; i < n; i++) {
        const double xc = x[3 * i + (size_t)c];
        if (xc < 0.0 || xc >= p->box[c])
          return error_set(err, REFSPH_EINVAL, "%s of particle %lld is %s, must be in [0, %s)",
                           engine_axis[c], (long long)id[i], error_fmt(a, xc),
                           error_fmt(b, p->box[c]));
      }
  if (h != NULL) {
    int kmin = 0;
    for (int c = 1; c < dim; c++)
      if (p->box[c] < p->box[kmin]) kmin = c;
    const double half = p->box[kmin] / 2.0;
    for (size_t i = 0; i < n; i++)
      if (k->gamma * h[i] >= half)
        return error_set(err, REFSPH_EINVAL, "h of particle %lld is %s, must be < %.6g (search "
                         "radius gamma_K h = %.6g must be < L/2 = %s on axis %s)",
                         (long long)id[i], error_fmt(a, h[i]), half / k->gamma,
                         k->gamma * h[i], error_fmt(b, half), engine_axis[kmin]);
  }
  return engine_check_unique(n, id, err);
}

int refsph_engine_get_field(const struct refsph_engine *e, const char *name, double *out) {
  if (e == NULL || out == NULL) return REFSPH_EINVAL;
  const struct space *s = &e->s;
  if (name != NULL && strcmp(name, "id") == 0) {
    for (size_t i = 0; i < s->nparts; i++) out[s->parts[i].index] = (double)s->parts[i].id;
    return REFSPH_OK;
  }
  const struct engine_field *f = engine_find_field(name);
  if (f == NULL)
    return error_set((struct error *)&e->err, REFSPH_EINVAL, "unknown field '%s'",
                     name ? name : "(null)");
  for (size_t i = 0; i < s->nparts; i++) {
    const char *base = (const char *)&s->parts[i] + f->offset;
    double *dst = out + s->parts[i].index * (size_t)f->comps;
    if (f->is_int) {
      for (int c = 0; c < f->comps; c++) dst[c] = (double)((const int *)base)[c];
    } else {
      for (int c = 0; c < f->comps; c++) dst[c] = ((const double *)base)[c];
    }
  }
  return REFSPH_OK;
}

int refsph_engine_set_field(struct refsph_engine *e, const char *name, const double *in) {
  if (e == NULL) return REFSPH_EINVAL;
  if (in == NULL) return error_set(&e->err, REFSPH_EINVAL, "no values given for field '%s'",
                                   name ? name : "(null)");
  struct space *s = &e->s;
  const size_t n = s->nparts;
  const int is_id = name != NULL && strcmp(name, "id") == 0;
  const struct engine_field *f = is_id ? NULL : engine_find_field(name);
  if (!is_id && f == NULL)
    return error_set(&e->err, REFSPH_EINVAL, "unknown field '%s'", name ? name : "(null)");
  int64_t *ids = calloc(n, sizeof *ids);
  if (ids == NULL) return error_set(&e->err, REFSPH_ENOMEM, "out of memory setting '%s'", name);
  int status = REFSPH_OK;
  char a[32];
  if (is_id) {
    for (size_t i = 0; i < n; i++) {
      if (!(in[i] >= -9.2e18 && in[i] <= 9.2e18 && in[i] == floor(in[i]))) {
        status = error_set(&e->err, REFSPH_EINVAL, "id at index %zu is %s, must be an integer",
                           i, error_fmt(a, in[i]));
        goto done;
      }
      ids[i] = (int64_t)in[i];
    }
    status = engine_check_particles(&e->params, &e->kernel, n, ids, NULL, NULL, NULL, NULL, NULL,
                                    &e->err);
    if (status == REFSPH_OK)
      for (size_t i = 0; i < n; i++) s->parts[i].id = ids[s->parts[i].index];
    goto done;
  }
  for (size_t i = 0; i < n; i++) ids[s->parts[i].index] = s->parts[i].id;
  const int ic = strcmp(name, "x") == 0 || strcmp(name, "v") == 0 || strcmp(name, "m") == 0 ||
                 strcmp(name, "h") == 0 || strcmp(name, "u") == 0;
  if (ic) {
    status = engine_check_particles(&e->params, &e->kernel, n, ids,
                                    strcmp(name, "x") == 0 ? in : NULL,
                                    strcmp(name, "v") == 0 ? in : NULL,
                                    strcmp(name, "m") == 0 ? in : NULL,
                                    strcmp(name, "h") == 0 ? in : NULL,
                                    strcmp(name, "u") == 0 ? in : NULL, &e->err);
  } else if (f->is_int) {
    /* time_bin: an integer bin 0 .. TIMELINE_MAX_BIN. */
    for (size_t i = 0; i < n && status == REFSPH_OK; i++)
      if (!(in[i] >= 0.0 && in[i] <= TIMELINE_MAX_BIN && in[i] == floor(in[i])))
        status = error_set(&e->err, REFSPH_EINVAL, "%s of particle %lld is %s, must be an "
                           "integer in [0, %d]", name, (long long)ids[i], error_fmt(a, in[i]),
                           TIMELINE_MAX_BIN);
  } else {
    for (size_t i = 0; i < n * (size_t)f->comps && status == REFSPH_OK; i++)
      if (!isfinite(in[i]))
        status = error_set(&e->err, REFSPH_EINVAL, "%s of particle %lld is %s, must be finite",
                           name, (long long)ids[i / (size_t)f->comps], error_fmt(a, in[i]));
  }
  if (status != REFSPH_OK) goto done;
  for (size_t i = 0; i < n; i++) {
    struct part *p = &s->parts[i];
    const double *src = in + p->index * (size_t)f->comps;
    char *base = (char *)p + f->offset;
    if (f->is_int) {
      for (int c = 0; c < f->comps; c++) ((int *)base)[c] = (int)src[c];
    } else {
      for (int c = 0; c < f->comps; c++) ((double *)base)[c] = src[c];
    }
  }
  if (strcmp(name, "x") == 0 || strcmp(name, "h") == 0) e->need_rebuild = true;

done:
  free(ids);
  return status;
}
