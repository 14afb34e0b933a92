"""The first K set bits of packed boolean masks (the neighbour build's selection).

A row's hit mask over its candidates is packed into 64-bit words (`pack_bits`);
a prefix sum of population counts finds the word holding the k-th hit and a
bit-select within the word its position (`select_bits`), so the first K hits
are taken in candidate order without sorting.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def pack_bits(mask):
    """Pack a bool array (..., 64·W) into uint64 words (..., W), bit b of word w = mask[64w+b]."""
    lead = mask.shape[:-1]
    n_words = mask.shape[-1] // 64
    m = mask.reshape(lead + (n_words, 2, 32)).astype(jnp.uint32)
    halves = jnp.sum(m << jnp.arange(32, dtype=jnp.uint32), axis=-1, dtype=jnp.uint32)
    return halves[..., 0].astype(jnp.uint64) | (halves[..., 1].astype(jnp.uint64) << 32)


def select_bits(words, k_max: int):
    """Candidate positions of the first ``k_max`` set bits of each row.

    Parameters
    ----------
    words : array of uint64, shape (..., W)
        Packed masks.
    k_max : int
        Number of output slots.

    Returns
    -------
    pos : array of int32, shape (..., k_max)
        Bit position ``64 w + b`` of the k-th set bit (undefined where k >= count).
    count : array of int32, shape (...)
        Number of set bits per row.
    """
    pop = jax.lax.population_count(words).astype(jnp.int32)
    incl = jnp.cumsum(pop, axis=-1)
    excl = incl - pop
    count = incl[..., -1]
    kk = jnp.arange(k_max, dtype=jnp.int32)
    n_words = words.shape[-1]
    if n_words <= 64:
        word_ix = jnp.sum(excl[..., None, :] <= kk[:, None], axis=-1, dtype=jnp.int32) - 1
    else:  # binary search for the last word whose exclusive prefix is <= k
        lo = jnp.zeros(words.shape[:-1] + (k_max,), jnp.int32)
        step = 1 << (n_words - 1).bit_length()
        while step:
            t = jnp.minimum(lo + step, n_words - 1)
            ok = jnp.take_along_axis(excl, t, axis=-1) <= kk
            lo = jnp.where(ok, t, lo)
            step >>= 1
        word_ix = lo
    word_ix = jnp.clip(word_ix, 0, n_words - 1)
    word = jnp.take_along_axis(words, word_ix, axis=-1)
    rank = kk - jnp.take_along_axis(excl, word_ix, axis=-1)
    bit = jnp.zeros_like(rank)
    one = jnp.uint64(1)
    for step in (32, 16, 8, 4, 2, 1):
        t = bit + step
        below = (one << t.astype(jnp.uint64)) - one
        c = jax.lax.population_count(word & below).astype(jnp.int32)
        bit = jnp.where(c <= rank, t, bit)
    return word_ix * 64 + bit, count
