"""LU factorisation of a band matrix with partial pivoting, and its solve, as ``lax.scan`` loops.

The band is stored by rows: ``band[q, d + lower] = A[q, q + d]`` for −lower ≤ d ≤ upper. The
elimination (as LAPACK's ``gbtrf``) keeps a window of the rows that can still be chosen as
pivot, rows k … k + lower, over the columns k … k + lower + upper that the pivot row can reach
(its fill-in included). Each step picks the largest pivot in the window, eliminates below it,
emits the row of U and the multipliers, and slides the window on by one row and one column.
Work and memory are O(size · lower · (lower + upper)): linear in the size for a fixed band.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

__all__ = ["lu_factor", "lu_solve", "to_dense"]


def _initial_window(band: Float[Array, "m w"], lower: int, upper: int) -> Float[Array, "l1 w2"]:
    """Rows 0 … lower over the columns 0 … lower + upper: entry (r, c) is A[r, c]."""
    m = band.shape[0]
    r = np.arange(lower + 1)[:, None]
    c = np.arange(lower + upper + 1)[None, :]
    d = c - r
    valid = (d >= -lower) & (d <= upper) & (r < m)
    rows = np.clip(r, 0, m - 1) + 0 * c
    cols = np.clip(d + lower, 0, lower + upper)
    return jnp.where(valid, band[rows, cols], 0.0)


def lu_factor(
    band: Float[Array, "m w"], lower: int, upper: int
) -> tuple[Float[Array, "m w2"], Float[Array, "m l"], Int[Array, " m"]]:
    """Factorise the band matrix: PA = LU. Returns the rows of U (``U[k, c] = U[k, k + c]``,
    c = 0 … lower + upper), the multipliers of each column (``L[k, r] = L[k + 1 + r, k]``) and
    the pivot of each step (row k + p swapped with row k)."""
    m = band.shape[0]
    width = lower + upper + 1
    # The row that enters the window after step k is row k + lower + 1, whose entries over the
    # window's new columns k + 1 … k + 1 + lower + upper are exactly its band row.
    entering = jnp.concatenate([band, jnp.zeros((lower + 1, width), band.dtype)])[lower + 1 : lower + 1 + m]

    def step(win, new_row):
        p = jnp.argmax(jnp.abs(win[:, 0]))
        top, other = win[0], win[p]
        win = win.at[p].set(top).at[0].set(other)
        mult = win[1:, 0] / other[0]
        rest = win[1:] - mult[:, None] * other[None, :]
        shifted = jnp.concatenate([rest[:, 1:], jnp.zeros((lower, 1), win.dtype)], axis=1)
        return jnp.concatenate([shifted, new_row[None, :]], axis=0), (other, mult, p)

    if lower == 0:
        # Upper triangular band: no elimination, no pivoting.
        return band, jnp.zeros((m, 0), band.dtype), jnp.zeros(m, dtype=jnp.int32)
    _, (u_rows, mults, pivots) = jax.lax.scan(step, _initial_window(band, lower, upper), entering)
    return u_rows, mults, pivots


def lu_solve(
    factors: tuple[Float[Array, "m w2"], Float[Array, "m l"], Int[Array, " m"]],
    rhs: Float[Array, " m"],
    lower: int,
    upper: int,
) -> Float[Array, " m"]:
    """x with A x = rhs, from :func:`lu_factor`'s factors."""
    u_rows, mults, pivots = factors
    m = rhs.shape[0]
    if lower == 0:
        return _back_substitute(u_rows, rhs, upper)

    # Forward: apply the swaps and the multipliers in the order of the elimination, on a
    # window of rhs rows k … k + lower.
    entering = jnp.concatenate([rhs, jnp.zeros(lower + 1, rhs.dtype)])[lower + 1 : lower + 1 + m]
    win0 = jnp.concatenate([rhs, jnp.zeros(lower + 1, rhs.dtype)])[: lower + 1]

    def forward(win, inputs):
        mult, p, new = inputs
        top, other = win[0], win[p]
        win = win.at[p].set(top).at[0].set(other)
        rest = win[1:] - mult * other
        return jnp.concatenate([rest, new[None]]), other

    _, z = jax.lax.scan(forward, win0, (mults, pivots, entering))
    return _back_substitute(u_rows, z, lower + upper)


def _back_substitute(u_rows: Float[Array, "m w"], z: Float[Array, " m"], reach: int) -> Float[Array, " m"]:
    """x with U x = z, U upper triangular with ``u_rows[k, c] = U[k, k + c]``, c ≤ reach."""
    if reach == 0:
        return z / u_rows[:, 0]

    def back(nxt, inputs):
        row, zk = inputs
        xk = (zk - jnp.dot(row[1:], nxt)) / row[0]
        return jnp.concatenate([xk[None], nxt[:-1]]), xk

    init = jnp.zeros(reach, z.dtype)
    _, x = jax.lax.scan(back, init, (u_rows[:, : reach + 1], z), reverse=True)
    return x


def to_dense(band: Float[Array, "m w"], lower: int, upper: int) -> Float[Array, "m m"]:
    """The dense matrix of a band (for tests)."""
    m = band.shape[0]
    q = np.arange(m)[:, None]
    j = q + np.arange(-lower, upper + 1)[None, :]
    dense = jnp.zeros((m, m), band.dtype)
    inside = (j >= 0) & (j < m)
    return dense.at[np.broadcast_to(q, j.shape)[inside], j[inside]].set(band[inside])
