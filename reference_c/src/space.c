/**
 * @file space.c
 * @brief Rebuilding the space: grid, parallel stable counting sort into top cells,
 * recursive stable split, task cells; and the per-step cell update.
 */
#include "space.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "error.h"
#include "hydro.h"
#include "refsph.h"
#include "threadpool.h"

/** Particles per block of the fixed-block passes (thread-count independent). */
#define SPACE_BLOCK 4096

/** Context of the rebuild's threadpool passes. */
struct space_rebuild_ctx {
  struct space *s;        /*!< the space */
  int *keys;              /*!< top cell of each particle (before the sort) */
  size_t nblocks;         /*!< blocks of the counting sort */
  size_t bsize;           /*!< particles per block */
  size_t *counts;         /*!< nblocks × ntop: counts, then write offsets */
  double *partial;        /*!< per-block maxima */
  struct space_split *split; /*!< per top cell split results */
  _Atomic int failed;     /*!< set by a mapper whose allocation failed */
};

/** Cells created by splitting one top cell (local indices into cells). */
struct space_split {
  struct cell *cells; /*!< descendants, in creation order */
  int n, cap;         /*!< used and allocated entries */
};

/** @brief Mapper: largest h of a fixed block of particles into partial[block]. */
static void space_h_max_mapper(void *chunk, size_t count, void *extra) {
  struct space_rebuild_ctx *ctx = extra;
  const struct part *p = chunk;
  double h = 0.0;
  for (size_t i = 0; i < count; i++) h = fmax(h, p[i].h);
  ctx->partial[(size_t)(p - ctx->s->parts) / SPACE_BLOCK] = h;
}

/** @brief Top cell index of a position (clamped to the grid). */
static int space_top_index(const struct space *s, const double x[3]) {
  int idx[3] = {0, 0, 0};
  for (int k = 0; k < s->geom.dim; k++) {
    int i = (int)floor(x[k] / s->width[k]);
    idx[k] = i < 0 ? 0 : i >= s->cdim[k] ? s->cdim[k] - 1 : i;
  }
  return (idx[0] * s->cdim[1] + idx[1]) * s->cdim[2] + idx[2];
}

/** @brief Mapper: top cell key of each particle; resets the displacements. */
static void space_key_mapper(void *chunk, size_t count, void *extra) {
  struct space_rebuild_ctx *ctx = extra;
  struct part *p = chunk;
  const size_t first = (size_t)(p - ctx->s->parts);
  for (size_t i = 0; i < count; i++) {
    ctx->keys[first + i] = space_top_index(ctx->s, p[i].x);
    p[i].x_diff[0] = p[i].x_diff[1] = p[i].x_diff[2] = 0.0;
  }
}

/** @brief Mapper: put each particle at its creation index in parts_tmp. */
static void space_index_mapper(void *chunk, size_t count, void *extra) {
  struct space_rebuild_ctx *ctx = extra;
  const struct part *p = chunk;
  for (size_t i = 0; i < count; i++) ctx->s->parts_tmp[p[i].index] = p[i];
}

/** @brief Mapper over block numbers: histogram of the keys of each block. */
static void space_count_mapper(void *chunk, size_t count, void *extra) {
  struct space_rebuild_ctx *ctx = extra;
  const size_t *blocks = chunk;
  const size_t ntop = (size_t)ctx->s->ntop;
  for (size_t b = 0; b < count; b++) {
    const size_t blk = blocks[b];
    size_t *cnt = ctx->counts + blk * ntop;
    memset(cnt, 0, ntop * sizeof *cnt);
    const size_t end = (blk + 1) * ctx->bsize < ctx->s->nparts ? (blk + 1) * ctx->bsize
                                                              : ctx->s->nparts;
    for (size_t i = blk * ctx->bsize; i < end; i++) cnt[ctx->keys[i]]++;
  }
}

/** @brief Mapper over block numbers: scatter each block's particles, in order. */
static void space_scatter_mapper(void *chunk, size_t count, void *extra) {
  struct space_rebuild_ctx *ctx = extra;
  const size_t *blocks = chunk;
  const size_t ntop = (size_t)ctx->s->ntop;
  for (size_t b = 0; b < count; b++) {
    const size_t blk = blocks[b];
    size_t *off = ctx->counts + blk * ntop;
    const size_t end = (blk + 1) * ctx->bsize < ctx->s->nparts ? (blk + 1) * ctx->bsize
                                                              : ctx->s->nparts;
    for (size_t i = blk * ctx->bsize; i < end; i++)
      ctx->s->parts_tmp[off[ctx->keys[i]]++] = ctx->s->parts[i];
  }
}

/** @brief Append a cell to a split result; returns its local index or -1 (no memory). */
static int space_split_push(struct space_split *sp, const struct cell *c) {
  if (sp->n == sp->cap) {
    const int cap = sp->cap ? 2 * sp->cap : 16;
    struct cell *cells = realloc(sp->cells, (size_t)cap * sizeof *cells);
    if (cells == NULL) return -1;
    sp->cells = cells;
    sp->cap = cap;
  }
  memcpy(&sp->cells[sp->n], c, sizeof *c);
  return sp->n++;
}

/**
 * @brief Split a cell if it holds too many particles and its children would still be
 * as wide as its particles' search radius; recurse into the children.
 * @param self local index of the cell in @p sp, or -1 for the top cell @p top
 * @return 0, or -1 if memory ran out
 */
static int space_split_rec(struct space *s, struct space_split *sp, struct cell *top, int self) {
  struct cell *c = self < 0 ? top : &sp->cells[self];
  const int dim = s->geom.dim;
  struct part *parts = s->parts + c->offset;
  const int count = c->count;
  double h_max = 0.0;
  for (int i = 0; i < count; i++) h_max = fmax(h_max, parts[i].h);
  c->h_max = h_max;
  if (count <= s->max_parts_per_cell || c->depth >= SPACE_MAX_DEPTH) return 0;
  for (int k = 0; k < dim; k++)
    if (0.5 * c->width[k] < s->gamma_k * h_max) return 0;

  /* Stable partition into the 2^dim children (bit k: upper half along axis k). */
  const int nch = 1 << dim;
  int counts[8] = {0}, start[8];
  double mid[3];
  for (int k = 0; k < dim; k++) mid[k] = c->loc[k] + 0.5 * c->width[k];
  unsigned char *child = malloc((size_t)count);
  if (count > 0 && child == NULL) return -1;
  for (int i = 0; i < count; i++) {
    int b = 0;
    for (int k = 0; k < dim; k++)
      if (parts[i].x[k] >= mid[k]) b |= 1 << k;
    child[i] = (unsigned char)b;
    counts[b]++;
  }
  start[0] = 0;
  for (int b = 1; b < nch; b++) start[b] = start[b - 1] + counts[b - 1];
  struct part *tmp = s->parts_tmp + c->offset;
  int fill[8];
  memcpy(fill, start, sizeof fill);
  for (int i = 0; i < count; i++) tmp[fill[child[i]]++] = parts[i];
  memcpy(parts, tmp, (size_t)count * sizeof *parts);
  free(child);

  /* Create the children, then recurse (the array may move: index, don't point). */
  int first = -1;
  for (int b = 0; b < nch; b++) {
    struct cell ch;
    memset(&ch, 0, sizeof ch);
    for (int k = 0; k < 3; k++) {
      const int upper = k < dim && (b >> k) & 1;
      ch.width[k] = k < dim ? 0.5 * c->width[k] : c->width[k];
      ch.loc[k] = c->loc[k] + (upper ? ch.width[k] : 0.0);
    }
    ch.offset = c->offset + (size_t)start[b];
    ch.count = counts[b];
    ch.parent = self;
    ch.depth = c->depth + 1;
    ch.top = c->top;
    const int idx = space_split_push(sp, &ch);
    if (idx < 0) return -1;
    if (b == 0) first = idx;
    c = self < 0 ? top : &sp->cells[self];
    c->progeny[b] = idx;
  }
  c->split = 1;
  c->nprogeny = nch;
  for (int b = 0; b < nch; b++)
    if (space_split_rec(s, sp, top, first + b) != 0) return -1;
  return 0;
}

/** @brief Mapper over top cells: split each into its tree. */
static void space_split_mapper(void *chunk, size_t count, void *extra) {
  struct space_rebuild_ctx *ctx = extra;
  struct cell *tops = chunk;
  for (size_t i = 0; i < count; i++) {
    const int t = (int)(&tops[i] - ctx->s->cells);
    if (space_split_rec(ctx->s, &ctx->split[t], &tops[i], -1) != 0)
      atomic_store_explicit(&ctx->failed, 1, memory_order_relaxed);
  }
}

/** @brief Mark task cells below (and including) @p c; @p tc is the task cell above or -1. */
static void space_mark_tcells(struct space *s, int c, int tc) {
  struct cell *cell = &s->cells[c];
  if (tc < 0 && (!cell->split || cell->count <= s->task_split)) {
    tc = c;
    cell->is_tcell = 1;
  }
  cell->tcell = tc;
  if (cell->split)
    for (int b = 0; b < cell->nprogeny; b++) space_mark_tcells(s, cell->progeny[b], tc);
}

/** @brief Choose the top-level grid for the largest smoothing length @p h_max. */
static void space_make_grid(struct space *s, double h_max) {
  const double target = SPACE_STRETCH * s->gamma_k * h_max;
  for (int k = 0; k < 3; k++) {
    int n = 1;
    if (k < s->geom.dim) {
      const double q = target > 0.0 ? floor(s->geom.box[k] / target) : SPACE_MAX_CDIM;
      n = q < 1.0 ? 1 : q > SPACE_MAX_CDIM ? SPACE_MAX_CDIM : (int)q;
    }
    s->cdim[k] = n;
  }
  /* No more top cells than particles (a cap that only bites for tiny h). */
  const size_t cap = s->nparts > 27 ? s->nparts : 27;
  while ((size_t)s->cdim[0] * s->cdim[1] * s->cdim[2] > cap) {
    int kmax = 0;
    for (int k = 1; k < 3; k++)
      if (s->cdim[k] > s->cdim[kmax]) kmax = k;
    s->cdim[kmax]--;
  }
  s->width_min = INFINITY;
  for (int k = 0; k < 3; k++) {
    s->width[k] = s->geom.box[k] / s->cdim[k];
    if (k < s->geom.dim) s->width_min = fmin(s->width_min, s->width[k]);
  }
  s->ntop = s->cdim[0] * s->cdim[1] * s->cdim[2];
}

/* Long (about 150 lines) on purpose: the passes (largest h, keys and counting sort,
 * top cells and trees, concatenation, task cells) share the buffers of one context
 * and one unwinding path (fail:), which read best in one place. */
int space_rebuild(struct space *s, struct threadpool *tp, struct error *err) {
  struct space_rebuild_ctx ctx;
  memset(&ctx, 0, sizeof ctx);
  ctx.s = s;
  atomic_init(&ctx.failed, 0);
  struct cell *cells = NULL;
  size_t *blocks = NULL;
  const size_t n = s->nparts;

  /* Creation order first: the sorts below are stable, so the cells and the order of
   * their particles (hence of every sum) then depend on the state alone, not on the
   * rebuilds before; a run restarted from a snapshot sums as the first run does
   * (docs/formats.md §2 "Restart files"). */
  threadpool_map(tp, space_index_mapper, s->parts, n, sizeof(struct part), 0, &ctx);
  {
    struct part *tmp = s->parts;
    s->parts = s->parts_tmp;
    s->parts_tmp = tmp;
  }

  /* Largest h: per-block maxima, merged in block order. */
  const size_t nhb = (n + SPACE_BLOCK - 1) / SPACE_BLOCK;
  ctx.partial = malloc(nhb * sizeof *ctx.partial);
  if (ctx.partial == NULL) goto fail;
  threadpool_map_blocks(tp, space_h_max_mapper, s->parts, n, sizeof(struct part), SPACE_BLOCK,
                        &ctx);
  double h_max = 0.0;
  for (size_t b = 0; b < nhb; b++) h_max = fmax(h_max, ctx.partial[b]);
  space_make_grid(s, h_max);
  const size_t ntop = (size_t)s->ntop;

  /* Keys, then a stable counting sort over fixed blocks: histograms per block,
   * offsets in (cell, block) order, scatter block by block. */
  ctx.keys = malloc(n * sizeof *ctx.keys);
  if (ctx.keys == NULL) goto fail;
  threadpool_map(tp, space_key_mapper, s->parts, n, sizeof(struct part), 0, &ctx);
  ctx.nblocks = (n + SPACE_BLOCK - 1) / SPACE_BLOCK;
  if (ctx.nblocks > 64) ctx.nblocks = 64;
  while (ctx.nblocks > 1 && ctx.nblocks * ntop > ((size_t)1 << 24)) ctx.nblocks /= 2;
  ctx.bsize = (n + ctx.nblocks - 1) / ctx.nblocks;
  ctx.counts = malloc(ctx.nblocks * ntop * sizeof *ctx.counts);
  blocks = malloc(ctx.nblocks * sizeof *blocks);
  cells = calloc(ntop, sizeof *cells);
  ctx.split = calloc(ntop, sizeof *ctx.split);
  if (ctx.counts == NULL || blocks == NULL || cells == NULL || ctx.split == NULL) goto fail;
  for (size_t b = 0; b < ctx.nblocks; b++) blocks[b] = b;
  threadpool_map(tp, space_count_mapper, blocks, ctx.nblocks, sizeof *blocks, 1, &ctx);
  size_t run = 0;
  for (size_t c = 0; c < ntop; c++) {
    cells[c].offset = run;
    for (size_t b = 0; b < ctx.nblocks; b++) {
      const size_t cnt = ctx.counts[b * ntop + c];
      ctx.counts[b * ntop + c] = run;
      run += cnt;
    }
    cells[c].count = (int)(run - cells[c].offset);
  }
  threadpool_map(tp, space_scatter_mapper, blocks, ctx.nblocks, sizeof *blocks, 1, &ctx);
  struct part *swap = s->parts;
  s->parts = s->parts_tmp;
  s->parts_tmp = swap;

  /* Top cells, then their trees (in parallel, each into its own list). */
  for (int i = 0; i < s->cdim[0]; i++)
    for (int j = 0; j < s->cdim[1]; j++)
      for (int k = 0; k < s->cdim[2]; k++) {
        const int c = (i * s->cdim[1] + j) * s->cdim[2] + k;
        const int ijk[3] = {i, j, k};
        for (int a = 0; a < 3; a++) {
          cells[c].loc[a] = ijk[a] * s->width[a];
          cells[c].width[a] = s->width[a];
        }
        cells[c].parent = -1;
        cells[c].top = c;
      }
  free(s->cells);
  s->cells = cells;
  s->ncells = (int)ntop;
  cells = NULL;
  threadpool_map(tp, space_split_mapper, s->cells, ntop, sizeof(struct cell), 1, &ctx);
  if (atomic_load_explicit(&ctx.failed, memory_order_relaxed)) goto fail;

  /* Concatenate: descendants of top cell t get global indices base + local. */
  size_t total = ntop;
  for (size_t t = 0; t < ntop; t++) total += (size_t)ctx.split[t].n;
  if (total > (size_t)1 << 30) goto fail;
  cells = realloc(s->cells, total * sizeof *cells);
  if (cells == NULL) goto fail;
  s->cells = cells;
  cells = NULL;
  size_t base = ntop;
  for (size_t t = 0; t < ntop; t++) {
    struct space_split *sp = &ctx.split[t];
    struct cell *top = &s->cells[t];
    if (top->split)
      for (int b = 0; b < top->nprogeny; b++) top->progeny[b] += (int)base;
    for (int l = 0; l < sp->n; l++) {
      struct cell *c = &s->cells[base + (size_t)l];
      memcpy(c, &sp->cells[l], sizeof *c);
      c->parent = c->parent < 0 ? (int)t : c->parent + (int)base;
      if (c->split)
        for (int b = 0; b < c->nprogeny; b++) c->progeny[b] += (int)base;
    }
    base += (size_t)sp->n;
  }
  s->ncells = (int)total;
  for (int c = 0; c < s->ncells; c++) {
    atomic_init(&s->cells[c].lock, 0);
    atomic_init(&s->cells[c].hold, 0);
    atomic_init(&s->cells[c].owner, (int)((size_t)s->cells[c].top * 1024 / ntop));
    s->cells[c].tcell = -1;
    s->cells[c].is_tcell = 0;
  }

  /* Task cells, in cell index order. */
  for (size_t t = 0; t < ntop; t++) space_mark_tcells(s, (int)t, -1);
  free(s->tcells);
  s->tcells = NULL;
  s->ntcells = 0;
  s->max_tcell_count = 0;
  for (int c = 0; c < s->ncells; c++) s->ntcells += s->cells[c].is_tcell;
  s->tcells = malloc((size_t)(s->ntcells > 0 ? s->ntcells : 1) * sizeof *s->tcells);
  if (s->tcells == NULL) goto fail;
  s->ntcells = 0;
  for (int c = 0; c < s->ncells; c++)
    if (s->cells[c].is_tcell) {
      s->tcells[s->ntcells++] = c;
      if (s->cells[c].count > s->max_tcell_count) s->max_tcell_count = s->cells[c].count;
    }

  for (size_t t = 0; t < ntop; t++) free(ctx.split[t].cells);
  free(ctx.split);
  free(ctx.counts);
  free(ctx.keys);
  free(ctx.partial);
  free(blocks);
  s->nrebuilds++;
  space_update(s, tp, false, 0);
  for (int k = 0; k < s->ntcells; k++) {
    struct cell *tc = &s->cells[s->tcells[k]];
    tc->reach = fmin(s->width_min, SPACE_TASK_STRETCH * s->gamma_k * tc->h_max);
  }
  return REFSPH_OK;

fail:
  if (ctx.split != NULL)
    for (size_t t = 0; t < (size_t)s->ntop; t++) free(ctx.split[t].cells);
  free(ctx.split);
  free(ctx.counts);
  free(ctx.keys);
  free(ctx.partial);
  free(blocks);
  free(cells);
  s->ncells = 0;
  s->ntcells = 0;
  return error_set(err, REFSPH_ENOMEM, "out of memory while building the cells (%zu particles)",
                   n);
}

/** Context of space_update. */
struct space_update_ctx {
  struct space *s;   /*!< the space */
  bool init_density; /*!< zero the density accumulators too */
  int max_bin;       /*!< ... of the particles with time_bin <= max_bin */
};

/** @brief Recompute h_max and dx_max of cell @p c's subtree, bottom-up. */
static void space_update_rec(struct space *s, int c, bool init_density, int max_bin) {
  struct cell *cell = &s->cells[c];
  double h_max = 0.0, dx2_max = 0.0;
  if (cell->split) {
    double dx_max = 0.0;
    for (int b = 0; b < cell->nprogeny; b++) {
      const int ch = cell->progeny[b];
      space_update_rec(s, ch, init_density, max_bin);
      h_max = fmax(h_max, s->cells[ch].h_max);
      dx_max = fmax(dx_max, s->cells[ch].dx_max);
    }
    cell->h_max = h_max;
    cell->dx_max = dx_max;
    return;
  }
  struct part *p = s->parts + cell->offset;
  for (int i = 0; i < cell->count; i++) {
    h_max = fmax(h_max, p[i].h);
    const double *d = p[i].x_diff;
    dx2_max = fmax(dx2_max, d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (init_density && p[i].time_bin <= max_bin) hydro_init_part(&p[i]);
  }
  cell->h_max = h_max;
  cell->dx_max = sqrt(dx2_max);
}

/** @brief Mapper over top cells for space_update. */
static void space_update_mapper(void *chunk, size_t count, void *extra) {
  struct space_update_ctx *ctx = extra;
  struct cell *tops = chunk;
  for (size_t i = 0; i < count; i++)
    space_update_rec(ctx->s, (int)(&tops[i] - ctx->s->cells), ctx->init_density, ctx->max_bin);
}

bool space_update(struct space *s, struct threadpool *tp, bool init_density, int max_bin) {
  struct space_update_ctx ctx = {s, init_density, max_bin};
  threadpool_map(tp, space_update_mapper, s->cells, (size_t)s->ntop, sizeof(struct cell), 0,
                 &ctx);
  double dx = 0.0;
  for (int t = 0; t < s->ntop; t++) dx = fmax(dx, s->cells[t].dx_max);
  s->dx_max = dx;
  bool rebuild = false;
  for (int k = 0; k < s->ntcells; k++)
    if (s->gamma_k * s->cells[s->tcells[k]].h_max > space_coverage(s, s->tcells[k])) rebuild = true;
  return rebuild;
}

void space_cell_h_max(struct space *s, int c) {
  struct cell *cell = &s->cells[c];
  double h_max = 0.0;
  if (cell->split) {
    for (int b = 0; b < cell->nprogeny; b++) {
      space_cell_h_max(s, cell->progeny[b]);
      h_max = fmax(h_max, s->cells[cell->progeny[b]].h_max);
    }
  } else {
    const struct part *p = s->parts + cell->offset;
    for (int i = 0; i < cell->count; i++) h_max = fmax(h_max, p[i].h);
  }
  cell->h_max = h_max;
}

void space_clean(struct space *s) {
  if (s == NULL) return;
  free(s->parts);
  free(s->parts_tmp);
  free(s->cells);
  free(s->tcells);
  memset(s, 0, sizeof *s);
}
