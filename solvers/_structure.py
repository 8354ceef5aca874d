"""The structure of a Jacobian, and the linear systems of an implicit step that exploit it.

A right-hand side f(y) tells, through a :class:`Sparsity`, which state components each rate
depends on. Two kinds of structure are used:

- **Passive components** (columns of the pattern with no entry: no rate depends on them, as work
  accumulators) stay out of the implicit system. With J = [[J_cc, 0], [J_pc, 0]] the system
  (σI − J)x = r splits exactly into (σI − J_cc)x_c = r_c and x_p = (r_p + J_pc x_c)/σ, so a linear
  invariant of f (cᵀf = 0, hence cᵀJ = 0) is kept by the implicit step as by an explicit one.
- **Sparse coupling.** The Jacobian is built from one forward-mode product per colour of a
  column colouring (columns of one colour share no row; Curtis, Powell & Reid 1974), so its cost
  depends on the number of colours, not on the size of the state. Where the coupled block is
  large and banded in a reverse Cuthill–McKee order, it is factorised as a band matrix
  (:mod:`solvers._banded`), in time linear in its size; otherwise its inverse is formed, and each
  stage costs one small matrix–vector product.
"""

from __future__ import annotations

import functools
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from jaxtyping import Array, Float

from . import _banded

__all__ = ["Sparsity", "Linearisation", "Factorisation", "linearise"]

# Up to this many coupled components the dense inverse is as fast as the band factorisation
# (measured: within the run-to-run noise at 45 and 99 coupled components); the band's loops
# win beyond, and they keep the cost linear in the size.
DENSE_LIMIT = 100


class Sparsity:
    """``pattern[i, j]``: rate i may depend on state component j (a superset of the true pattern
    is safe; a missing entry makes the Jacobian wrong), a dense boolean matrix or a SciPy sparse
    one (held sparse: a row of 10⁴ oscillators has a 5·10⁴-square pattern with 10⁶ entries).
    Hashable, so that it can be a static option of a solver. Everything derived from it
    (colouring, ordering, index arrays) is plain NumPy, computed once per pattern."""

    def __init__(self, pattern):
        if scipy.sparse.issparse(pattern):
            p = scipy.sparse.csr_array(pattern, dtype=bool)
        else:
            dense = np.array(pattern, dtype=bool)
            if dense.ndim != 2:
                raise ValueError(f"sparsity: expected a square boolean pattern, got shape {dense.shape}")
            p = scipy.sparse.csr_array(dense)
        if p.ndim != 2 or p.shape[0] != p.shape[1]:
            raise ValueError(f"sparsity: expected a square boolean pattern, got shape {p.shape}")
        p.eliminate_zeros()
        p.sort_indices()
        self.pattern = p
        self._key = (p.shape, p.indptr.tobytes(), p.indices.tobytes())

    @classmethod
    def dense(cls, size: int) -> "Sparsity":
        return cls(np.ones((size, size), dtype=bool))

    def __hash__(self) -> int:
        return hash(self._key)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sparsity) and self._key == other._key

    def __repr__(self) -> str:
        return (f"Sparsity(size={self.size}, coupled={self.coupled.size}, colours={self.n_colours}, "
                f"band={self.bandwidth}, solve={'band' if self.use_band else 'dense'})")

    @property
    def size(self) -> int:
        return self.pattern.shape[0]

    @functools.cached_property
    def coupled(self) -> np.ndarray:
        """State components some rate depends on: the unknowns of the implicit system, in the
        order of the linear algebra (reverse Cuthill–McKee where the band solve is used, so that
        the block is banded; the state's own order otherwise)."""
        return self._banded_order if self.use_band else self._dependent

    @functools.cached_property
    def _dependent(self) -> np.ndarray:
        """State components some rate depends on, in the state's order."""
        return np.flatnonzero(np.bincount(self.pattern.indices, minlength=self.size) > 0)

    def _sub(self, rows: np.ndarray, cols: np.ndarray):
        return self.pattern[rows][:, cols]

    @functools.cached_property
    def _banded_order(self) -> np.ndarray:
        """:attr:`_dependent` in reverse Cuthill–McKee order."""
        cols = self._dependent
        block = scipy.sparse.csr_matrix(self._sub(cols, cols))
        sym = (block + block.T).astype(bool).tocsr()
        return cols[scipy.sparse.csgraph.reverse_cuthill_mckee(sym, symmetric_mode=True)]

    @functools.cached_property
    def passive(self) -> np.ndarray:
        """State components no rate depends on (work accumulators)."""
        return np.setdiff1d(np.arange(self.size), self._dependent)

    @functools.cached_property
    def contiguous(self) -> bool:
        """Whether the coupled components come first, in order, and the passive ones after, so
        that the split is two slices instead of two gathers."""
        nc = self.coupled.size
        return bool(np.array_equal(self.coupled, np.arange(nc)) and np.array_equal(self.passive, np.arange(nc, self.size)))

    @functools.cached_property
    def block(self) -> np.ndarray:
        """The pattern of the coupled block, in the order of :attr:`coupled`, dense (the dense
        solve's small blocks only)."""
        return self._sub(self.coupled, self.coupled).toarray()

    @functools.cached_property
    def passive_pattern(self) -> np.ndarray:
        """Which passive rows depend on which coupled columns, dense (the dense solve only)."""
        return self._sub(self.passive, self.coupled).toarray()

    @functools.cached_property
    def _banded_entries(self) -> tuple[np.ndarray, np.ndarray]:
        order = self._banded_order
        coo = self._sub(order, order).tocoo()
        return np.asarray(coo.row), np.asarray(coo.col)

    @functools.cached_property
    def bandwidth(self) -> tuple[int, int]:
        """(lower, upper) bandwidth of the coupled block in reverse Cuthill–McKee order."""
        i, j = self._banded_entries
        if i.size == 0:
            return 0, 0
        return int(max(0, (i - j).max())), int(max(0, (j - i).max()))

    @functools.cached_property
    def band_mask(self) -> np.ndarray:
        """(coupled, lower + upper + 1): ``mask[q, d + lower]`` where the coupled block (banded
        order) has an entry (q, q + d)."""
        lo, up = self.bandwidth
        i, j = self._banded_entries
        mask = np.zeros((self._banded_order.size, lo + up + 1), dtype=bool)
        mask[i, j - i + lo] = True
        return mask

    @functools.cached_property
    def use_band(self) -> bool:
        lo, up = self.bandwidth
        nc = self._dependent.size
        return nc > DENSE_LIMIT and (lo + up + 1) * 4 < nc

    @functools.cached_property
    def _rows_of_coupled(self):
        """The pattern's columns of :attr:`coupled`, column-major: which rows each depends on."""
        return scipy.sparse.csc_matrix(self.pattern[:, self.coupled])

    @functools.cached_property
    def colours(self) -> np.ndarray:
        """A colour for each coupled component: two components of one colour never appear in the
        same row (of any rate, coupled or passive). Greedy in the banded order (at most
        lower + upper + 1 colours for a band); the identity where that is no fewer."""
        cols = self._rows_of_coupled
        nc = cols.shape[1]
        greedy = np.full(nc, -1)
        used: list[set[int]] = [set() for _ in range(cols.shape[0])]
        where = {c: k for k, c in enumerate(self.coupled)}
        for c in self._banded_order:
            j = where[c]
            touched = cols.indices[cols.indptr[j] : cols.indptr[j + 1]]
            taken = set().union(*(used[i] for i in touched)) if touched.size else set()
            colour = 0
            while colour in taken:
                colour += 1
            greedy[j] = colour
            for i in touched:
                used[i].add(colour)
        if greedy.size and greedy.max() + 1 >= nc:
            return np.arange(nc)
        return greedy

    @property
    def n_colours(self) -> int:
        return int(self.colours.max()) + 1 if self.colours.size else 0

    @property
    def identity_colouring(self) -> bool:
        return bool(np.array_equal(self.colours, np.arange(self.coupled.size)))

    @functools.cached_property
    def seeds(self) -> np.ndarray:
        """(colours, size): the tangent of each colour, 1 on its components."""
        s = np.zeros((self.n_colours, self.size))
        s[self.colours, self.coupled] = 1.0
        return s

    @functools.cached_property
    def column_of(self) -> np.ndarray:
        """For every row i and colour c, the position (in :attr:`coupled`) of the one coupled
        column of colour c that row i depends on (0 where there is none; the compressed entry is
        then exactly zero)."""
        coo = self._rows_of_coupled.tocoo()
        idx = np.zeros((self.size, self.n_colours), dtype=int)
        idx[np.asarray(coo.row), self.colours[np.asarray(coo.col)]] = np.asarray(coo.col)
        return idx


def _take(x: Array, index: np.ndarray, start: int, stop: int, contiguous: bool) -> Array:
    return x[start:stop] if contiguous else x[index]


class Linearisation(eqx.Module):
    """f(y) and ∂f/∂y at one state, the Jacobian held compressed: ``values[i, c]`` is the entry
    of row i in the one column of colour c that row i depends on."""

    f0: Float[Array, " N"]
    values: Float[Array, "N C"]
    sparsity: Sparsity = eqx.field(static=True)

    def coupled_rows(self, x: Float[Array, "N ..."]) -> Float[Array, "nc ..."]:
        sp = self.sparsity
        return _take(x, sp.coupled, 0, sp.coupled.size, sp.contiguous)

    def passive_rows(self, x: Float[Array, "N ..."]) -> Float[Array, "np ..."]:
        sp = self.sparsity
        return _take(x, sp.passive, sp.coupled.size, sp.size, sp.contiguous)

    def coupled_block(self) -> Float[Array, "nc nc"]:
        """J_cc as a dense matrix, in the order of ``sparsity.coupled``."""
        sp = self.sparsity
        rows = self.coupled_rows(self.values)
        if sp.identity_colouring:
            return rows
        return jnp.where(sp.block, rows[:, sp.colours], 0.0)

    def passive_block(self) -> Float[Array, "np nc"]:
        """J_pc as a dense matrix (columns in the order of ``sparsity.coupled``)."""
        sp = self.sparsity
        rows = self.passive_rows(self.values)
        if sp.identity_colouring:
            return rows
        return jnp.where(sp.passive_pattern, rows[:, sp.colours], 0.0)

    def coupled_band(self) -> Float[Array, "nc w"]:
        """J_cc in band storage: ``band[q, d + lower] = J_cc[q, q + d]``."""
        sp = self.sparsity
        lo, up = sp.bandwidth
        nc = sp.coupled.size
        q = np.arange(nc)[:, None]
        j = q + np.arange(-lo, up + 1)[None, :]
        jc = np.clip(j, 0, nc - 1)
        return jnp.where(sp.band_mask, self.values[sp.coupled[q], sp.colours[jc]], 0.0)

    def coupled_times(self, x: Float[Array, " nc"]) -> Float[Array, " nc"]:
        """J_cc x, from the compressed entries."""
        sp = self.sparsity
        idx = sp.column_of[sp.coupled]
        return jnp.sum(self.coupled_rows(self.values) * x[idx], axis=1)

    def spectral_radius(self, iterations: int = 6) -> Float[Array, ""]:
        """An estimate of the largest |eigenvalue| of J_cc: power iteration from a fixed start
        with components of both signs. A dominant stiff mode (well separated) is found in one
        or two iterations; among comparable eigenvalues it is a lower estimate within about a
        factor of two."""
        nc = self.sparsity.coupled.size
        v = jnp.asarray(1.0 + 0.5 * np.cos(np.arange(nc) * 2.4), self.values.dtype)
        norm = jnp.linalg.norm(v)
        rho = jnp.zeros((), self.values.dtype)
        for _ in range(iterations):
            w = self.coupled_times(v / norm)
            rho = jnp.linalg.norm(w)
            v, norm = w, jnp.where(rho > 0, rho, 1.0)
        return rho

    def passive_times(self, x_coupled: Float[Array, " nc"]) -> Float[Array, " np"]:
        """J_pc x for x on the coupled components, from the compressed entries."""
        sp = self.sparsity
        idx = sp.column_of[sp.passive]
        return jnp.sum(self.passive_rows(self.values) * x_coupled[idx], axis=1)


def linearise(fn: Callable[[Array], Array], y: Float[Array, " N"], sparsity: Sparsity) -> Linearisation:
    """f(y) and its compressed Jacobian: one linearisation, one batched forward-mode product per
    colour."""
    f0, jvp = jax.linearize(fn, y)
    seeds = jnp.asarray(sparsity.seeds, dtype=y.dtype)
    values = jax.vmap(jvp)(seeds).T
    return Linearisation(f0, values, sparsity)


class Factorisation(eqx.Module):
    """σI − J_cc factorised (its inverse, or a band LU), with what the passive rows need."""

    lin: Linearisation
    sigma: Float[Array, ""]
    factors: tuple
    passive: Array | None

    def __init__(self, lin: Linearisation, sigma: Float[Array, ""]):
        self.lin, self.sigma = lin, sigma
        sp = lin.sparsity
        if sp.use_band:
            lo, up = sp.bandwidth
            band = (-lin.coupled_band()).at[:, lo].add(sigma)
            self.factors = _banded.lu_factor(band, lo, up)
            self.passive = None
        else:
            m = sigma * jnp.eye(sp.coupled.size, dtype=lin.values.dtype) - lin.coupled_block()
            # The explicit inverse: each stage then costs a small matrix-vector product instead of
            # a LAPACK triangular solve, whose call overhead dominates at these sizes.
            self.factors = (jnp.linalg.inv(m),)
            self.passive = lin.passive_block() if sp.passive.size else None

    def solve(self, rhs: Float[Array, " N"]) -> Float[Array, " N"]:
        """x with (σI − J)x = rhs."""
        sp = self.lin.sparsity
        r_c = self.lin.coupled_rows(rhs)
        if sp.use_band:
            x_c = _banded.lu_solve(self.factors, r_c, *sp.bandwidth)
        else:
            x_c = self.factors[0] @ r_c
        if not sp.passive.size:
            return x_c if sp.contiguous else jnp.zeros_like(rhs).at[sp.coupled].set(x_c)
        j_x = self.passive @ x_c if self.passive is not None else self.lin.passive_times(x_c)
        x_p = (self.lin.passive_rows(rhs) + j_x) / self.sigma
        if sp.contiguous:
            return jnp.concatenate([x_c, x_p])
        return jnp.zeros_like(rhs).at[sp.coupled].set(x_c).at[sp.passive].set(x_p)
