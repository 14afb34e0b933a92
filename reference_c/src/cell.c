/**
 * @file cell.c
 * @brief Hierarchical cell locks (QuickSched, Gonnet, Chalk & Schaller 2016, §3.3).
 */
#include "cell.h"

int cell_locktree(struct cell *cells, int c) {
  struct cell *cell = &cells[c];
  /* Cheap early exits: someone below is locked, or the cell itself is taken. */
  if (atomic_load_explicit(&cell->hold, memory_order_acquire) != 0) return 1;
  if (atomic_exchange_explicit(&cell->lock, 1, memory_order_acquire) != 0) return 1;
  /* A descendant may have been locked between the two checks: look again. */
  if (atomic_load_explicit(&cell->hold, memory_order_acquire) != 0) {
    atomic_store_explicit(&cell->lock, 0, memory_order_release);
    return 1;
  }

  /* Climb up the tree: briefly lock each ancestor to add a hold on it. */
  int failed_at = -1;
  for (int p = cell->parent; p >= 0; p = cells[p].parent) {
    if (atomic_exchange_explicit(&cells[p].lock, 1, memory_order_acquire) != 0) {
      failed_at = p;
      break;
    }
    atomic_fetch_add_explicit(&cells[p].hold, 1, memory_order_relaxed);
    atomic_store_explicit(&cells[p].lock, 0, memory_order_release);
  }
  if (failed_at < 0) return 0;

  /* An ancestor is locked: give back the holds taken below it and the lock itself. */
  for (int p = cell->parent; p != failed_at; p = cells[p].parent)
    atomic_fetch_sub_explicit(&cells[p].hold, 1, memory_order_release);
  atomic_store_explicit(&cell->lock, 0, memory_order_release);
  return 1;
}

void cell_unlocktree(struct cell *cells, int c) {
  atomic_store_explicit(&cells[c].lock, 0, memory_order_release);
  for (int p = cells[c].parent; p >= 0; p = cells[p].parent)
    atomic_fetch_sub_explicit(&cells[p].hold, 1, memory_order_release);
}

bool cell_related(const struct cell *cells, int a, int b) {
  for (int p = a; p >= 0; p = cells[p].parent)
    if (p == b) return true;
  for (int p = b; p >= 0; p = cells[p].parent)
    if (p == a) return true;
  return false;
}
