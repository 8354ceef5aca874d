"""The second-moment model's stationary problem: its unknowns, residual, scale and Jacobian
pattern (``docs/model.md`` § 11.8).

Under stationary input the model's second moment M and mean μ settle where their rates vanish;
the accumulators then grow at constant rates, the stationary powers. The unknowns are the
independent entries of the band: the upper triangle (uu, uu̇, u̇u̇) of each diagonal block Mᵣᵣ,
all four entries of each block Mᵣ,ᵣ₊ₖ (1 ≤ k ≤ b), and μ; the residual is their rates with the
accumulators left out. The rate of a block (r, s) depends only on blocks between oscillators
r − 1 − b and s + b + 1 (the impacts of pairs r − 1, r, s − 1, s, each reading its band
neighbours), which gives the Jacobian's pattern: a band in the oscillator index, so its colouring
needs a number of colours that does not grow with n.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._moments import MomentBalance, MomentState

__all__ = ["SteadyLayout", "steady_layout", "residual", "state_of", "initial_guess", "scale_of", "rate_scale_of", "rates"]


@dataclasses.dataclass(frozen=True, eq=False)
class SteadyLayout:
    """Index arrays between the unknowns x (size N) and the band storage of :class:`MomentState`
    (NumPy, static: one per row length and band, cached). ``gather[d, r, i, j]``: the unknown held in band slot (d, r, i, j), −1 for
    a structural zero; ``pick[q]``: the flat band slot whose rate is the residual of block unknown
    q (q < ``blocks``); the last 2n unknowns are μ. ``span``: (N, 2), the first and last oscillator
    of each unknown's block."""

    n: int
    bandwidth: int
    gather: np.ndarray
    pick: np.ndarray
    blocks: int
    size: int
    span: np.ndarray

    def pattern(self):
        """The Jacobian's pattern (SciPy sparse): unknown q's rate may depend on unknown p when p's
        block lies within oscillators [r − 1 − b, s + b + 1] of q's block (r, s) (module
        docstring; a superset of the true pattern)."""
        import scipy.sparse

        lo, hi = self.span[:, 0], self.span[:, 1]
        b = self.bandwidth
        rows, cols = [], []
        order = np.argsort(lo, kind="stable")
        lo_sorted = lo[order]
        for q in range(self.size):
            # candidates: blocks starting at or after lo_q − 1 − b and ending at or before hi_q + b + 1
            start = np.searchsorted(lo_sorted, lo[q] - 1 - b, side="left")
            stop = np.searchsorted(lo_sorted, hi[q] + b + 1, side="right")
            cand = order[start:stop]
            cand = cand[hi[cand] <= hi[q] + b + 1]
            rows.append(np.full(cand.size, q))
            cols.append(cand)
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        return scipy.sparse.csr_array((np.ones(rows.size, bool), (rows, cols)), shape=(self.size, self.size))


@functools.lru_cache(maxsize=32)
def steady_layout(n: int, bandwidth: int) -> SteadyLayout:
    """The layout of the stationary unknowns of a row of ``n`` with band ``bandwidth``."""
    b = bandwidth
    ids: dict[tuple, int] = {}
    span: list[tuple[int, int]] = []
    for r in range(n):
        for i, j in ((0, 0), (0, 1), (1, 1)):
            ids[(r, r, i, j)] = len(span)
            span.append((r, r))
    for k in range(1, b + 1):
        for r in range(n - k):
            for i in range(2):
                for j in range(2):
                    ids[(r, r + k, i, j)] = len(span)
                    span.append((r, r + k))
    blocks = len(span)
    span += [(r, r) for r in range(n) for _ in range(2)]
    gather = -np.ones((2 * b + 1, n, 2, 2), dtype=int)
    for k in range(-b, b + 1):
        for r in range(max(0, -k), min(n, n - k)):
            s = r + k
            for i in range(2):
                for j in range(2):
                    if k > 0:
                        gather[b + k, r, i, j] = ids[(r, s, i, j)]
                    elif k < 0:
                        gather[b + k, r, i, j] = ids[(s, r, j, i)]
                    else:
                        gather[b, r, i, j] = ids[(r, r, min(i, j), max(i, j))]
    pick = np.zeros(blocks, dtype=int)
    for (r, s, i, j), q in ids.items():
        pick[q] = np.ravel_multi_index((b + s - r, r, i, j), gather.shape)
    return SteadyLayout(n, b, gather, pick, blocks, blocks + 2 * n, np.asarray(span))


def state_of(layout: SteadyLayout, x: Float[Array, " N"]) -> MomentState:
    """The model state of the unknowns ``x`` (accumulators zero)."""
    n = layout.n
    inside = layout.gather >= 0
    m = jnp.where(inside, x[np.clip(layout.gather, 0, None)], 0.0)
    mu = x[layout.blocks:].reshape(n, 2)
    return MomentState(m, mu, jnp.zeros(n - 1, x.dtype), jnp.zeros(n, x.dtype), jnp.zeros(n, x.dtype))


def residual(layout: SteadyLayout, balance: MomentBalance, x: Float[Array, " N"]) -> Float[Array, " N"]:
    """The rates of the unknowns (the model's right-hand side at t = 0, a stationary scene)."""
    d = balance.vector_field(0.0, state_of(layout, x))
    return jnp.concatenate([d.second_moment.reshape(-1)[layout.pick], d.mean.reshape(-1)])


def rates(layout: SteadyLayout, balance: MomentBalance, x: Float[Array, " N"]) -> MomentState:
    """Every rate at ``x``, the accumulators' (the powers) included."""
    return balance.vector_field(0.0, state_of(layout, x))


def initial_guess(layout: SteadyLayout, balance: MomentBalance) -> Float[Array, " N"]:
    """C_lin, the stationary covariance of the contact-free row, with zero mean."""
    c = balance.stationary.reshape(-1)[layout.pick]
    return jnp.concatenate([c, jnp.zeros(2 * layout.n, c.dtype)])


def scale_of(layout: SteadyLayout, balance: MomentBalance) -> Float[Array, " N"]:
    """The size of each unknown: √(C_lin,ii C_lin,jj) for a block entry (i of oscillator r, j of s),
    √C_lin,ii for a mean."""
    b = layout.bandwidth
    diag = jnp.stack([balance.stationary[b, :, 0, 0], balance.stationary[b, :, 1, 1]], -1)  # (n, 2)
    d, r, i, j = np.unravel_index(layout.pick, layout.gather.shape)
    s = r + d - b
    blocks = jnp.sqrt(diag[r, i] * diag[s, j])
    return jax.lax.stop_gradient(jnp.concatenate([blocks, jnp.sqrt(diag).reshape(-1)]))


def rate_scale_of(layout: SteadyLayout, balance: MomentBalance, scale: Float[Array, " N"]) -> Float[Array, " N"]:
    """The size of each rate: the unknown's scale times √(ωᵣωₛ) of its block's oscillators (a
    residual of 1 in these units moves the unknown by its own size per radian)."""
    omega = jax.lax.stop_gradient(balance.omega)
    return scale * jnp.sqrt(omega[layout.span[:, 0]] * omega[layout.span[:, 1]])
