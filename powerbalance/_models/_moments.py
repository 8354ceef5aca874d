"""The second-moment power balance: the row's covariance under random base motion, drained by
impacts.

Each oscillator r is the linear SDOF of the direct simulator, zᵣ = (uᵣ, u̇ᵣ) relative to its base,
dzᵣ = Aᵣzᵣ dt − eᵥ aᵣ(t) dt with Aᵣ = [[0, 1], [−ωᵣ², −cᵣ/mᵣ]], cᵣ = ηᵣkᵣ/ωᵣ, driven by the
delayed base acceleration aᵣ(t) = a(t − τᵣ). The state is the second moment M = E[z zᵀ] (a band
of blocks Mᵣₛ = E[zᵣ zₛᵀ], |r − s| ≤ b), the mean μ = E[z] and the work accumulators. Between
impacts M follows the Lyapunov equation of the row with the input term Q that makes the
stationary covariance of the contact-free row, C_lin (the frequency integral of the delayed
input through each oscillator's receptance), its fixed point. An impact of pair r is an
instantaneous, momentum-conserving velocity jump of restitution ε; impacts arrive at Rice's
rate of up-crossings of the gap by the relative displacement xᵣ = uᵣ − uᵣ₊₁, its density at
the gap that of a Gaussian cut at the gap (``closure="truncated"``), of the Gibbs density of a
contact of finite stiffness (``"soft"``) or of the uncut Gaussian (``"gaussian"``),
the crossing speed conditionally Gaussian. Every relation, choice and its evidence:
``docs/model.md`` § 11.

The books close as a linear invariant: the stored energy Σ ½(kᵣMᵤᵤ + mᵣMᵥᵥ) is linear in M, and
each joule that leaves it is booked in the internal work (cᵣ⟨u̇ᵣ²⟩), the collision work (the
energy lost per impact, ½m_iV²(1 − ε²), at the impact rate) or comes from the input work.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import log_ndtr, ndtr
from jaxtyping import Array, Float

from .._relations import _oscillator as osc
from .._relations import _pair as pair
from .._relations._contact import contact_damping_ratio, kelvin_voigt_restitution
from .._direct._ground_motion import arrival_delays
from .._excitation import _stationary
from .._excitation._envelopes import Stationary
from .._scene import Scene
from . import _soft_barrier

__all__ = ["MomentState", "MomentBalance", "stationary_covariance", "QUADRATURE"]


class MomentState(eqx.Module):
    """The state of the second-moment model.

    ``second_moment[b + k, r]`` is the 2 × 2 block E[zᵣ zᵣ₊ₖᵀ] for k = −b … b (zero where r + k is
    outside the row), so each block is held twice (as (r, s) and, transposed, as (s, r));
    ``mean[r]`` is E[zᵣ]; the accumulators are those of the paper model's state. ``cross[r, j]``
    (``input="spectral"`` only) is χᵣⱼ = E[zᵣ cⱼ] e^{iωⱼt}, the cross-moment of oscillator r's state
    with the complex amplitude cⱼ of the input's spectral component j, as (real, imaginary) parts.
    """

    second_moment: Float[Array, "... d n 2 2"]
    mean: Float[Array, "... n 2"]
    collision_work: Float[Array, "... n-1"]
    internal_work: Float[Array, "... n"]
    input_work: Float[Array, "... n"]
    cross: Float[Array, "... n w 2 2"] | None = None  # E[zᵣ c_j] e^{iω_j t} at the nodes (re, im); input="spectral"
    # scenes with damage only (docs/model.md § 14.2): A = ∫ ½kᵣ(t) d⟨uᵣ²⟩, the potential energy's
    # change at the stiffness of each instant (J); the released work is A − ½kᵣ⟨uᵣ²⟩ (released_work)
    potential_work: Float[Array, "... n"] | None = None


# The quadrature of the stationary covariance (shared with the input power of a spectrum):
# ``powerbalance._excitation._stationary``. tests/test_moments.py checks it against scipy's adaptive
# quad, and against the closed-form Lyapunov solution, to 1e-8.
QUADRATURE = _stationary.QUADRATURE


def _receptance(omega: Array, omega_r: Array, damping_rate: Array, delay: Array) -> Array:
    """(…, 2): the response (uᵣ, u̇ᵣ) to a unit base acceleration e^{iωt} arriving τᵣ late:
    −(1, iω) e^{−iωτᵣ}/(ωᵣ² − ω² + iω cᵣ/mᵣ)."""
    h = -jnp.exp(-1j * omega * delay) / (omega_r**2 - omega**2 + 1j * omega * damping_rate)
    return jnp.stack([h, 1j * omega * h], axis=-1)


@eqx.filter_jit
def stationary_covariance(scene: Scene, bandwidth: int, quadrature: dict | None = None) -> Float[Array, "d n 2 2"]:
    """C_lin in the band storage of :class:`MomentState`: the stationary covariance of the
    contact-free row (each oscillator on its own base, no contacts) under the scene's base
    acceleration (one-sided PSD G over [f_lo, f_hi], delayed by τᵣ = xᵣ/c),

        C_lin,rs = ∫ G(f) Re[hᵣ(ω) hₛ(ω)ᴴ] df,   ω = 2πf,

    hᵣ of :func:`_receptance`, by Gauss–Legendre quadrature on panels that resolve the resonance
    peaks of both oscillators (``QUADRATURE``). Differentiable in every scene value; compiled once
    per row length and bandwidth."""
    q = dict(QUADRATURE, **(quadrature or {}))
    n, b = scene.n, bandwidth
    omega = osc.natural_frequency(scene.mass, scene.stiffness)
    rate = osc.viscous_damping(scene.mass, scene.stiffness, scene.loss_factor) / scene.mass  # cᵣ/mᵣ
    zeta = 0.5 * rate / omega
    delay = arrival_delays(scene)

    def block(r, s):
        peaks = jnp.concatenate([
            _stationary.resonance_breaks(omega[r], zeta[r], q["PEAK_LEVELS"]),
            _stationary.resonance_breaks(omega[s], zeta[s], q["PEAK_LEVELS"]),
        ])
        nodes, weights = _stationary.spectral_nodes(scene, peaks, q)
        h_r = _receptance(nodes, omega[r], rate[r], delay[r])
        h_s = _receptance(nodes, omega[s], rate[s], delay[s])
        return jnp.einsum("w,wi,wj->ij", weights, h_r, jnp.conj(h_s)).real

    rows = np.arange(n)
    upper = []
    for k in range(b + 1):
        s = np.minimum(rows + k, n - 1)
        blocks = jax.vmap(block)(jnp.asarray(rows), jnp.asarray(s))
        upper.append(jnp.where(jnp.asarray(rows + k < n)[:, None, None], blocks, 0.0))
    upper = jnp.stack(upper)  # (b + 1, n, 2, 2): k = 0 … b
    lower = flip(jnp.concatenate([jnp.zeros((b, n, 2, 2)), upper]), b)[:b]  # k = −b … −1
    return jnp.concatenate([lower, upper])


# The quadrature of the spectral input (``input="spectral"``): one node set for the whole row,
# panels resolving every oscillator's resonance (ω(1 ± ζ4ʲ), j < PEAK_LEVELS), the spectrum's
# breakpoints and UNIFORM_PANELS equal panels over the band, GL_NODES nodes on each. Its C_lin
# against the per-block quadrature (``QUADRATURE``, itself within 1e-8 of SciPy's adaptive quad):
# ≤ 5.3e-10 of the largest entry with 12 nodes a panel, 1.8e-8 with 10, 6.2e-7 with 8 (the
# presets, two validation rows, three fuzz rows); tests/test_moments.py.
SPECTRAL_QUADRATURE = {"GL_NODES": 12, "PEAK_LEVELS": 6, "UNIFORM_PANELS": 16}


def spectral_node_count(n: int, breakpoints: int = 0, quadrature: dict | None = None) -> int:
    """The number of nodes of :func:`row_nodes` on a row of n (``breakpoints``: the spectrum's)."""
    q = dict(SPECTRAL_QUADRATURE, **(quadrature or {}))
    return q["GL_NODES"] * (2 * q["PEAK_LEVELS"] * n + breakpoints + q["UNIFORM_PANELS"])


def row_nodes(scene: Scene, quadrature: dict | None = None) -> tuple[Float[Array, " w"], Float[Array, " w"]]:
    """(ωⱼ (rad/s), σⱼ²): the spectral components of the row's input, the base acceleration
    a(t) = Re Σⱼ cⱼ e^{iωⱼt} with independent circular Gaussian cⱼ, E|cⱼ|² = 2σⱼ², σⱼ² = G(fⱼ)Δfⱼ
    (the weights of :func:`~powerbalance._excitation._stationary.spectral_nodes` on panels that
    resolve every oscillator's resonance)."""
    q = dict(SPECTRAL_QUADRATURE, **(quadrature or {}))
    omega = osc.natural_frequency(scene.mass, scene.stiffness)
    zeta = 0.5 * osc.viscous_damping(scene.mass, scene.stiffness, scene.loss_factor) / scene.mass / omega
    peaks = jax.vmap(lambda w, z: _stationary.resonance_breaks(w, z, q["PEAK_LEVELS"]))(omega, zeta).ravel()
    return _stationary.spectral_nodes(scene, peaks, q)


def _row_receptance(scene: Scene, nodes: Array) -> Array:
    """hᵣⱼ (n, w, 2): the response (uᵣ, u̇ᵣ) to the unit delayed component e^{iωⱼ(t − τᵣ)}."""
    omega = osc.natural_frequency(scene.mass, scene.stiffness)
    rate = osc.viscous_damping(scene.mass, scene.stiffness, scene.loss_factor) / scene.mass
    delay = arrival_delays(scene)
    return jax.vmap(lambda w, c, d: _receptance(nodes, w, c, d))(omega, rate, delay)


def nodal_covariance(h: Array, weights: Array, b: int) -> Float[Array, "d n 2 2"]:
    """C_lin in band storage from the nodes: Σⱼ σⱼ² Re[hᵣⱼ hₛⱼᴴ]."""
    n = h.shape[0]
    blocks = []
    for k in range(-b, b + 1):
        hs = shift(h, k)
        blocks.append(jnp.einsum("j,rja,rjb->rab", weights, h, jnp.conj(hs)).real)
    out = jnp.stack(blocks)
    mask = np.array([[0 <= r + k < n for r in range(n)] for k in range(-b, b + 1)])
    return jnp.where(jnp.asarray(mask)[:, :, None, None], out, 0.0)


# -- the band storage ------------------------------------------------------------------------------
def shift(x: Array, k: int) -> Array:
    """x[r + k] along the first axis, zero where r + k is outside it."""
    n = x.shape[0]
    if k == 0:
        return x
    pad = jnp.zeros((abs(k),) + x.shape[1:], x.dtype)
    return jnp.concatenate([x[k:], pad]) if k > 0 else jnp.concatenate([pad, x[: n + k]])


def flip(m: Float[Array, "d n 2 2"], b: int) -> Float[Array, "d n 2 2"]:
    """The band of Mᵀ: F(M)[b + k, r] = M[b − k, r + k]ᵀ, the block (r, r + k) read from its mirror."""
    return jnp.stack([jnp.swapaxes(shift(m[b - k], k), -1, -2) for k in range(-b, b + 1)])


def relative_block(m: Float[Array, "... d n 2 2"], b: int) -> Float[Array, "... n-1 2 2"]:
    """The raw second moment of each pair's relative motion (xᵣ, ẋᵣ), xᵣ = uᵣ − uᵣ₊₁, from the band
    storage: Mᵣᵣ + Mᵣ₊₁ᵣ₊₁ − Mᵣᵣ₊₁ − Mᵣᵣ₊₁ᵀ (the neighbour blocks taken zero without a band, b = 0)."""
    d0 = m[..., b, :, :, :]
    rel = d0[..., :-1, :, :] + d0[..., 1:, :, :]
    if b >= 1:
        d1 = m[..., b + 1, :-1, :, :]
        rel = rel - d1 - jnp.swapaxes(d1, -1, -2)
    return rel


@functools.lru_cache(maxsize=64)
def _pair_index(n: int, b: int) -> tuple[np.ndarray, ...]:
    """Gather indices into the band of C for G[j, p] = Cov(z_{p+j}, z_p − z_{p+1}), j = −b … b + 1:
    the band rows of the blocks (p + j, p) and (p + j, p + 1) (k = −j and k = 1 − j) with the masks
    of those inside the band, the mask of p + j inside the row, and p + j clipped to it."""
    j = np.arange(-b, b + 2)[:, None]
    p = np.arange(n - 1)[None, :]
    s = p + j
    inside = (s >= 0) & (s < n)
    k1, k2 = -j + 0 * p, 1 - j + 0 * p
    ok1 = inside & (np.abs(k1) <= b)
    ok2 = inside & (np.abs(k2) <= b)
    return np.clip(k1 + b, 0, 2 * b), ok1, np.clip(k2 + b, 0, 2 * b), ok2, inside, np.clip(s, 0, n - 1)


def _outer_v(left: Array, right: Array) -> Array:
    """e_v ⊗ right scaled, as 2 × 2 blocks: rows (u, v), only the v row non-zero."""
    zero = jnp.zeros_like(right)
    return jnp.stack([zero, right], axis=-2) * left[..., None, None]


class MomentBalance(eqx.Module):
    """The second-moment model of ``scene`` (module docstring; ``docs/model.md`` § 11).

    ``bandwidth``: the blocks Mᵣₛ kept, |r − s| ≤ b (``None``: all, b = n − 1, the full
    covariance; a band keeps the cost linear in n, its error measured in
    ``benchmarks/moments.py``). ``closure``: ``"truncated"`` (the relative displacement a Gaussian
    cut at the gap, :func:`truncated_density`), ``"soft"`` (the Gibbs density of the pair's spring
    and its contact spring, :mod:`._soft_barrier`, whose rigid limit is the cut Gaussian) or
    ``"gaussian"``. The restitution is that of a
    free two-mass impact on the Kelvin–Voigt contact (:func:`kelvin_voigt_restitution`);
    ``impact`` and ``crossing`` as :class:`powerbalance.MomentModel`'s.
    """

    scene: Scene
    stationary: Float[Array, "d n 2 2"]  # C_lin, the stationary covariance without contacts
    input_term: Float[Array, "d n 2 2"]  # Q = −(A C_lin + C_lin Aᵀ), once per model (every rate uses it)
    nodes: Float[Array, " w"] | None  # ωⱼ of the spectral input (input="spectral")
    node_weights: Float[Array, " w"] | None  # σⱼ²
    lag: Float[Array, "n w 2"] | None  # (cos ωⱼτᵣ, sin ωⱼτᵣ)
    bandwidth: int = eqx.field(static=True)
    closure: str = eqx.field(static=True)
    input: str = eqx.field(static=True)
    impact: str = eqx.field(static=True)
    crossing: str = eqx.field(static=True)

    def __init__(self, scene: Scene, bandwidth: int | None = None, stationary: Array | None = None,
                 closure: str = "truncated", input: str = "equivalent", quadrature: dict | None = None,
                 impact: str = "free", crossing: str = "symmetric"):
        if closure not in CLOSURES:
            raise ValueError(f"closure: expected one of {', '.join(repr(c) for c in CLOSURES)}, got {closure!r}")
        if input not in INPUTS:
            raise ValueError(f"input: expected one of {', '.join(repr(c) for c in INPUTS)}, got {input!r}")
        if impact not in IMPACTS:
            raise ValueError(f"impact: expected one of {', '.join(repr(c) for c in IMPACTS)}, got {impact!r}")
        if crossing not in CROSSINGS:
            raise ValueError(f"crossing: expected one of {', '.join(repr(c) for c in CROSSINGS)}, got {crossing!r}")
        self.closure, self.input, self.impact, self.crossing = closure, input, impact, crossing
        n = scene.n
        b = n - 1 if bandwidth is None else int(bandwidth)
        if b < 0:
            raise ValueError(f"bandwidth: must be >= 0, got {bandwidth!r}")
        b = min(b, n - 1)
        self.scene = scene
        self.bandwidth = b
        if input == "spectral":
            self.nodes, self.node_weights = row_nodes(scene, quadrature)
            phase = self.nodes[None, :] * arrival_delays(scene)[:, None]
            self.lag = jnp.stack([jnp.cos(phase), jnp.sin(phase)], -1)
            if stationary is None:
                stationary = nodal_covariance(_row_receptance(scene, self.nodes), self.node_weights, b)
        else:
            self.nodes = self.node_weights = self.lag = None
        self.stationary = stationary_covariance(scene, b) if stationary is None else stationary
        # the input that makes C_lin the fixed point of the free row
        self.input_term = -self._free_rate(self.stationary)

    # -- constants ----------------------------------------------------------------------------------
    @property
    def omega(self) -> Float[Array, " n"]:
        return osc.natural_frequency(self.scene.mass, self.scene.stiffness)

    @property
    def damping(self) -> Float[Array, " n"]:
        """cᵣ = ηᵣkᵣ/ωᵣ (N s/m), the direct simulator's dashpot."""
        s = self.scene
        return osc.viscous_damping(s.mass, s.stiffness, s.loss_factor)

    @property
    def drift(self) -> Float[Array, " n 2 2"]:
        """Aᵣ = [[0, 1], [−ωᵣ², −cᵣ/mᵣ]]."""
        s = self.scene
        one, zero = jnp.ones(s.n), jnp.zeros(s.n)
        return jnp.stack([jnp.stack([zero, one], -1), jnp.stack([-self.omega**2, -self.damping / s.mass], -1)], -2)

    def _free_rate(self, m: Array) -> Array:
        """A M + M Aᵀ over the band."""
        b, a = self.bandwidth, self.drift
        a_t = jnp.swapaxes(a, -1, -2)
        return jnp.stack([a @ m[b + k] + m[b + k] @ shift(a_t, k) for k in range(-b, b + 1)])

    @property
    def restitution(self) -> Float[Array, " n-1"]:
        """ε of each contact (free impact of the Kelvin–Voigt contact, no tension)."""
        return kelvin_voigt_restitution(contact_damping_ratio(self.scene))

    def input_power(self) -> Float[Array, " n"]:
        """The exact stationary input power of each contact-free oscillator, cᵣ C_lin,u̇ᵣu̇ᵣ (W)."""
        return self.damping * self.stationary[self.bandwidth, :, 1, 1]

    # -- the state ------------------------------------------------------------------------------------
    def initial_state(self, energy=None, phase=None) -> MomentState:
        """At rest: every moment zero."""
        if energy is not None or phase is not None:
            raise ValueError("energy0/phase0: the second-moment model starts at rest (its state is a covariance)")
        s, d = self.scene, 2 * self.bandwidth + 1
        cross = None if self.nodes is None else jnp.zeros((s.n, self.nodes.shape[0], 2, 2))
        return MomentState(jnp.zeros((d, s.n, 2, 2)), jnp.zeros((s.n, 2)), jnp.zeros(s.n - 1), jnp.zeros(s.n), jnp.zeros(s.n), cross,
                           None if s.damage is None else jnp.zeros(s.n))

    def at(self, y: MomentState) -> "MomentBalance":
        """The model of the row as the state ``y`` has degraded it (``docs/model.md`` § 14): each
        property at its law's factor of the state's works; the input (its term Q, its nodes) that
        of the undamaged row. Without damage, the model itself."""
        damage = self.scene.damage
        if damage is None:
            return self
        return eqx.tree_at(lambda m: m.scene, self, damage.degraded(self.scene, y.internal_work, y.collision_work))

    def energy(self, y: MomentState) -> Float[Array, "... n"]:
        """Eᵣ = ½kᵣ⟨uᵣ²⟩ + ½mᵣ⟨u̇ᵣ²⟩ (J), the mean oscillator energy (kᵣ degraded to the state's
        internal work on a scene with damage)."""
        s, b = self.scene, self.bandwidth
        diag = y.second_moment[..., b, :, :, :]
        k = s.stiffness if s.damage is None else s.stiffness * s.damage.oscillator_factors(y.internal_work)[0]
        return 0.5 * (k * diag[..., 0, 0] + s.mass * diag[..., 1, 1])

    def relative_moments(self, y: MomentState) -> tuple[Array, Array]:
        """⟨xᵣ²⟩ and ⟨ẋᵣ²⟩ (raw second moments) of each pair's relative motion."""
        b = self.bandwidth
        if b < 1:
            raise ValueError("relative_moments: needs bandwidth >= 1")
        rel = relative_block(y.second_moment, b)
        return rel[..., 0, 0], rel[..., 1, 1]

    def difference_energy(self, y: MomentState) -> Float[Array, "... n-1"]:
        """½m_iᵣ⟨ẋᵣ²⟩ + ½k_iᵣ⟨xᵣ²⟩ (J): the direct ensemble's difference energy, the
        counterpart of the paper's Ê."""
        s = self.scene
        xx, vv = self.relative_moments(y)
        if s.damage is None:
            k_i = pair.interaction_stiffness(s.stiffness)
        else:  # the stiffness of each state (histories: (T, n))
            k = s.stiffness * s.damage.oscillator_factors(y.internal_work)[0]
            k_i = k[..., :-1] * k[..., 1:] / (k[..., :-1] + k[..., 1:])
        return 0.5 * pair.interaction_mass(s.mass) * vv + 0.5 * k_i * xx

    # -- impacts ---------------------------------------------------------------------------------------
    def impacts(self, m: Array, mu: Array) -> dict[str, Array]:
        """Per pair r: the impact rate ν (Rice's up-crossings of the level λ = Δ − μ_x, Gaussian
        closure), the rate-weighted impulse moments ν⟨J⟩, ν⟨J(V − μ_ẋ)⟩ and ν⟨J²⟩, the power lost
        ν⟨L⟩, and y[j, r] = ν⟨J E[z_{r+j} | impact]⟩ for the oscillators of the band."""
        s, b, n = self.scene, self.bandwidth, self.scene.n
        eps = self.restitution
        m_i = pair.interaction_mass(s.mass)
        mu_shift = jnp.stack([shift(mu, k) for k in range(-b, b + 1)])  # [b + k, r] = μ_{r+k}
        c = m - mu[None, :, :, None] * mu_shift[:, :, None, :]  # centred blocks
        k1, ok1, k2, ok2, inside, s_idx = _pair_index(n, b)
        # G[j, r] = Cov(z_{r+j}, (x_r, ẋ_r)) = C(r+j, r) − C(r+j, r+1), j = −b … b + 1.
        g = jnp.where(ok1[..., None, None], c[k1, s_idx], 0.0) - jnp.where(ok2[..., None, None], c[k2, s_idx], 0.0)
        cov = g[b] - g[b + 1]  # S = Cov((x, ẋ)), from the same numbers as G (the books use it)
        mean = mu[:-1] - mu[1:]  # (μ_x, μ_ẋ)
        scale = s.gap * s.gap
        sxx = jnp.maximum(cov[:, 0, 0], 0.0) + _FLOOR * scale
        sxv = 0.5 * (cov[:, 0, 1] + cov[:, 1, 0])
        svv = jnp.maximum(cov[:, 1, 1], 0.0) + _FLOOR * scale * self.omega.max() ** 2
        level = s.gap - mean[:, 0]  # λ: the gap, from the mean relative displacement
        mu_c = mean[:, 1] + sxv / sxx * level  # E[ẋ | x = Δ]
        var_c = jnp.maximum(svv - sxv * sxv / sxx, _CONDITIONAL_FLOOR * svv)  # Var[ẋ | x = Δ]
        sd_c = jnp.sqrt(var_c)
        if self.closure == "soft":
            density = jax.vmap(_soft_barrier.gap_density)(level, sxx, self.barrier_stiffness())
        elif self.closure == "truncated":
            density = truncated_density(level, sxx)
        else:
            density = jnp.exp(-0.5 * level * level / sxx) / jnp.sqrt(2 * jnp.pi * sxx)  # p_x(Δ)
        # The closure is a distribution only where S is positive definite: 1 − ρ² = det S/(S_xx S_ẋẋ)
        # > 0. Below _DEFINITE (a correlation of x and ẋ beyond 0.995, far from any state of a
        # row from rest, where 1 − ρ² ≥ 1/4) the impacts are switched off by a C¹ ramp, and the
        # free row relaxes the pair back towards its positive stationary covariance.
        definite = (cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]) / (sxx * svv)
        ramp = jnp.clip(definite / _DEFINITE, 0.0, 1.0)
        density = density * ramp * ramp * (3 - 2 * ramp)
        a = mu_c / sd_c
        big_phi, small_phi = ndtr(a), jnp.exp(-0.5 * a * a) / jnp.sqrt(2 * jnp.pi)
        # ∫₀^∞ Vʲ N(V; μ_c, s_c²) dV, j = 1, 2, 3 (truncated-normal moments)
        i1 = mu_c * big_phi + sd_c * small_phi
        i2 = (mu_c**2 + var_c) * big_phi + mu_c * sd_c * small_phi
        i3 = (mu_c**3 + 3 * mu_c * var_c) * big_phi + (mu_c**2 + 2 * var_c) * sd_c * small_phi
        det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
        det = jnp.where(jnp.abs(det) > _FLOOR * sxx * svv, det, _FLOOR * sxx * svv)
        impulse = m_i * (1 + eps)  # J = m_i(1 + ε)V
        rate = density * i1
        j1 = density * impulse * i2  # ν⟨J⟩
        jv = density * impulse * (i3 - mean[:, 1] * i2)  # ν⟨J(V − μ_ẋ)⟩
        j2 = density * impulse**2 * i3  # ν⟨J²⟩
        loss = density * 0.5 * m_i * (1 - eps * eps) * i3  # ν⟨L⟩, L = ½m_iV²(1 − ε²)
        w = eps_v = None  # the crossing-speed nodes' weights and ε(V) there, of the speed-by-speed laws
        if self.impact in ("restoring", "contact"):
            v, w, kappa, lam = self._held_contact(g, cov, mean, level, mu, mu_c, sd_c, det)
            eps_v = jnp.sqrt(jnp.clip(1.0 - lam, 0.0, 1.0))
        if self.impact == "restoring":
            # ε(V) = ε₀ + Δε(V): the free impact's part in closed form, Δε's by quadrature
            d_eps = eps_v - eps[:, None]
            d2, d3, dd3 = (jnp.sum(w * v**2 * d_eps, 1), jnp.sum(w * v**3 * d_eps, 1), jnp.sum(w * v**3 * d_eps**2, 1))
            j1 = j1 + density * m_i * d2
            jv = jv + density * m_i * (d3 - mean[:, 1] * d2)
            j2 = j2 + density * m_i**2 * (2 * (1 + eps) * d3 + dd3)
            loss = loss - density * 0.5 * m_i * (2 * eps * d3 + dd3)
        elif self.impact == "contact":
            # the kick is the contact force's impulse m_iV j(κ(V), ζ) (the pair's springs give the
            # rest of the rebound, through the free part), the loss the contact's ½m_iV²λ; the
            # kick's square is set so that the relative velocity's variance falls by 2ν⟨L⟩/m_i
            # (the books): ν⟨J²⟩ = 2m_i(ν⟨JV⟩ − ν⟨L⟩), which is not the square of the mean kick
            # (at κ = 1.73, 2j − λ = 0.236 against j² = 0.070): the kicks at a given V spread
            d_j = _contact_impulse(kappa, contact_damping_ratio(s)[:, None]) - (1 + eps[:, None])
            d_lam = lam - (1 - eps * eps)[:, None]
            dj2, dj3, dl3 = jnp.sum(w * v**2 * d_j, 1), jnp.sum(w * v**3 * d_j, 1), jnp.sum(w * v**3 * d_lam, 1)
            j1 = j1 + density * m_i * dj2
            jv = jv + density * m_i * (dj3 - mean[:, 1] * dj2)
            loss = loss + density * 0.5 * m_i * dl3
            j_v = density * m_i * ((1 + eps) * i3 + dj3)  # ν⟨JV⟩
            j2 = 2 * m_i * jnp.maximum(j_v - loss, 0.0)
        if self.crossing == "departing":
            # the pairs at the gap are arrivals and departures, and a departure leaves at εV, so it
            # spends 1/ε as long there as its arrival: the density p_x(Δ) holds the Gaussian's
            # pairs plus the departures' lingering, D = 1 + ∫₀^∞ N(V; μ_c, s_c²)(1/ε(V) − 1) dV
            # times the Gaussian's, and the rate is 1/D of the symmetric rule's (the mirror-image
            # split Φ + ∫₀^∞ N/ε at μ_c = 0; D = 1 for elastic impacts at every state)
            share = 1.0 / (1.0 + _dwell(big_phi, eps, w, eps_v))
            density = density * share
            rate, j1, jv, j2, loss = rate * share, j1 * share, jv * share, j2 * share, loss * share
        # E[z_s | x = Δ, ẋ = V] = μ_s + G_s S⁻¹ (λ, V − μ_ẋ): solve S w = (ν⟨J⟩λ, ν⟨J(V − μ_ẋ)⟩).
        r1, r2 = j1 * level, jv
        w1 = (cov[:, 1, 1] * r1 - cov[:, 0, 1] * r2) / det
        w2 = (-cov[:, 1, 0] * r1 + cov[:, 0, 0] * r2) / det
        weight = jnp.stack([w1, w2], -1)  # (p, 2)
        mu_s = jnp.where(inside[..., None], mu[s_idx], 0.0)  # μ_{r+j}
        y = j1[None, :, None] * mu_s + jnp.einsum("jrab,rb->jra", g, weight)
        y = jnp.where(inside[..., None], y, 0.0)
        return {"rate": rate, "j1": j1, "jv": jv, "j2": j2, "loss": loss, "y": y, "impact": density * 0.5 * m_i * i3, "weight": weight}

    def barrier_stiffness(self) -> Float[Array, " n-1"]:
        """κ = k_c/(m_i ω_x²) of each pair, ω_x² = ⟨ẋ²⟩/⟨x²⟩ of the contact-free pair (C_lin): the
        contact's stiffness over the pair's own, the ratio of the two potentials of the Gibbs
        density that ``closure="soft"`` takes (:mod:`._soft_barrier`, which holds it in its
        ``KAPPA_RANGE``)."""
        s = self.scene
        rel = relative_block(self.stationary, self.bandwidth)
        return s.contact_stiffness * rel[:, 0, 0] / (pair.interaction_mass(s.mass) * rel[:, 1, 1])

    def _held_contact(self, g, cov, mean, level, mu, mu_c, sd_c, det):
        """The crossing speeds V (p, k), their weights dV·φ(V) (φ = N(V; μ_c, s_c²)) and the loss
        fraction λ(κ(V), ζ_c) of a contact held by the pair's springs (``docs/model.md`` § 11.3),
        κ = a(V)/(ω_c V) with
        a(V) = ωᵣ²E[uᵣ | x = Δ, ẋ = V] − ωᵣ₊₁²E[uᵣ₊₁ | x = Δ, ẋ = V] (the springs' pull out of the
        contact, from the Gaussian regression, linear in V; held at ≥ 0), by Gauss–Legendre on
        [0, max(μ_c, 0) + 10 s_c]. λ tends to the free impact's as V grows (κ → 0), so the laws'
        quadratures carry only their corrections to the free impact; the books hold pointwise in V,
        so they close whatever its error. ``det``: det S, floored. Returns V, the weights, κ(V) and λ."""
        s, b = self.scene, self.bandwidth
        m_i = pair.interaction_mass(s.mass)
        # S⁻¹ (λ, V − μ_ẋ) = p + q V, det S floored as in impacts (finite derivatives at rest)
        p1 = (cov[:, 1, 1] * level + cov[:, 0, 1] * mean[:, 1]) / det
        q1 = -cov[:, 0, 1] / det
        p2 = (-cov[:, 1, 0] * level - cov[:, 0, 0] * mean[:, 1]) / det
        q2 = cov[:, 0, 0] / det
        om2 = self.omega**2
        gl, gr = g[b][:, 0, :], g[b + 1][:, 0, :]  # Cov(u_r, (x, ẋ)), Cov(u_{r+1}, (x, ẋ))
        a0 = om2[:-1] * (mu[:-1, 0] + gl[:, 0] * p1 + gl[:, 1] * p2) - om2[1:] * (mu[1:, 0] + gr[:, 0] * p1 + gr[:, 1] * p2)
        a1 = om2[:-1] * (gl[:, 0] * q1 + gl[:, 1] * q2) - om2[1:] * (gr[:, 0] * q1 + gr[:, 1] * q2)
        x, w = _stationary._gauss_legendre(_SPEED_NODES)
        top = jnp.maximum(mu_c, 0.0) + 10.0 * sd_c
        v = 0.5 * top[:, None] * (jnp.asarray(x)[None, :] + 1.0)  # (p, k)
        dv = 0.5 * top[:, None] * jnp.asarray(w)[None, :]
        phi = jnp.exp(-0.5 * ((v - mu_c[:, None]) / sd_c[:, None]) ** 2) / (jnp.sqrt(2 * jnp.pi) * sd_c[:, None])
        omega_c = jnp.sqrt(s.contact_stiffness / m_i)
        kappa = jnp.maximum(a0[:, None] + a1[:, None] * v, 0.0) / (omega_c[:, None] * v)
        return v, dv * phi, kappa, _loss_fraction(kappa, contact_damping_ratio(s)[:, None])

    def work_variance_rates(self, y: MomentState) -> tuple[Float[Array, " n"], Float[Array, " n-1"]]:
        """d Var(W)/dt across realisations at the state ``y`` (one time), of each oscillator's
        internal work and each pair's collision work (J²/s; ``docs/model.md`` § 14.3), at the
        properties ``y`` has degraded to.

        Internal work: W = ∫c u̇² dt with u̇ Gaussian, so Cov(cu̇²(t), cu̇²(t + τ)) = 2c²R(τ)² and
        d Var W/dt = 4c²∫₀^∞ R(τ)² dτ, R(τ) = e_u̇ᵀ e^{Aτ} C e_u̇ with C the oscillator's covariance
        and A its own drift (the impacts are not taken to shorten the velocity's correlation: that
        halved the spread against Gaussian ensembles, § 14.3): ∫₀^∞ R² dτ =
        −(e_u̇ ⊗ e_u̇)ᵀ (A ⊕ A)⁻¹ (C e_u̇ ⊗ C e_u̇). Collision work: impacts as a Poisson stream of
        losses L ∝ V², V Rayleigh at the crossings (the free impact's, exact there at zero
        conditional mean speed), so ⟨L²⟩ = 2⟨L⟩² and d Var W_c/dt = ν⟨L²⟩ = 2(ν⟨L⟩)²/ν."""
        model = self.at(y)
        b = model.bandwidth
        cov = y.second_moment[b] - y.mean[:, :, None] * y.mean[:, None, :]
        internal = 4.0 * model.damping**2 * jax.vmap(velocity_correlation_square_integral)(model.drift, cov)
        stats = model.pair_statistics(y)
        rate, some = stats["rate"], stats["rate"] > 0
        per = jnp.where(some, stats["work_per_collision"], 0.0)  # ⟨L⟩ per impact (NaN where none)
        collision = jnp.where(some, 2.0 * rate * per * per, 0.0)
        return internal, collision

    def pair_statistics(self, y: MomentState) -> dict[str, Array]:
        """Per pair at the state ``y`` (one time): the impact rate ν (1/s), the mean impact energy
        ½m_i⟨V²⟩ (J), the restitution ε (of the restoring law: √(1 − ⟨L⟩/⟨½m_iV²⟩)), the collision work per impact (J) and the difference
        energy (J) — the model's side of ``pb.validate``'s diagnostics."""
        b = self.bandwidth
        m = 0.5 * (y.second_moment + flip(y.second_moment, b))
        imp = self.impacts(m, y.mean)
        rate = imp["rate"]
        some = rate > 0
        per = lambda x: jnp.where(some, x / jnp.where(some, rate, 1.0), jnp.nan)  # noqa: E731
        return {
            "rate": rate,
            "impact": per(imp["impact"]),
            # the energy-equivalent restitution √(1 − ⟨L⟩/⟨½m_iV²⟩): ε itself for the free impact,
            # the loss-weighted mean of ε(V) for the restoring law
            "restitution": self.restitution if self.impact == "free" else jnp.where(
                some, jnp.sqrt(jnp.clip(1 - imp["loss"] / jnp.where(some, imp["impact"], 1.0), 0.0, 1.0)), jnp.nan),
            "work_per_collision": per(imp["loss"]),
            "difference_energy": self.difference_energy(y),
        }

    def vector_field(self, t, y: MomentState, args=None) -> MomentState:
        """d/dt of the state (module docstring); a scene with damage at the state's degraded
        properties, the stored energy its softening releases booked on its own (§ 14)."""
        if self.scene.damage is not None:
            return self.at(y)._degrading_rates(t, y)
        return self._rates(t, y)

    def _degrading_rates(self, t, y: MomentState) -> MomentState:
        dy = self._rates(t, y)
        # A stiffness falling at a given displacement releases ½⟨u²⟩|dk|, in all −∫½k̇⟨u²⟩dt =
        # −½k⟨u²⟩ + ∫½k d⟨u²⟩ (from rest). The state carries the integral, whose rate ½kṀᵤᵤ is linear
        # in the rates (so that the books stay a linear invariant of the steps, § 14.2).
        potential = 0.5 * self.scene.stiffness * dy.second_moment[self.bandwidth, :, 0, 0]
        return eqx.tree_at(lambda d: d.potential_work, dy, potential, is_leaf=lambda x: x is None)

    def released_work(self, y: MomentState) -> Float[Array, "... n"]:
        """The stored energy released by softening stiffnesses since rest (J; zero without damage):
        −∫½k̇ᵣ⟨uᵣ²⟩dt = A − ½kᵣ⟨uᵣ²⟩ with A = ∫½kᵣ d⟨uᵣ²⟩ (``potential_work``)."""
        if y.potential_work is None:
            return jnp.zeros_like(y.internal_work)
        s, b = self.scene, self.bandwidth
        k = s.stiffness * s.damage.oscillator_factors(y.internal_work)[0]
        return y.potential_work - 0.5 * k * y.second_moment[..., b, :, 0, 0]

    def _rates(self, t, y: MomentState) -> MomentState:
        s, b, n = self.scene, self.bandwidth, self.scene.n
        m = 0.5 * (y.second_moment + flip(y.second_moment, b))
        mu = y.mean
        q = self.input_term
        if self.input == "spectral":
            q, chi, dchi = self._spectral_input(t, y.cross)
        elif not isinstance(s.envelope, Stationary):
            # uniformly modulated input (docs/model.md § 12.4): block (r, r + k) of the input term
            # scaled by e(t − τᵣ)·e(t − τᵣ₊ₖ), exact for modulated white noise
            e = s.envelope(t - arrival_delays(s))
            q = jnp.stack([q[b + k] * (e * shift(e, k))[:, None, None] for k in range(-b, b + 1)])
        dm = self._free_rate(m) + q
        dmu = jnp.einsum("rij,rj->ri", self.drift, mu)
        d_input = 0.5 * (s.stiffness * q[b, :, 0, 0] + s.mass * q[b, :, 1, 1])
        d_internal = self.damping * m[b, :, 1, 1]
        if self.input == "spectral":
            pack = lambda c: jnp.stack(c, -1)  # noqa: E731
        if n == 1:
            return MomentState(dm, dmu, jnp.zeros(0), d_internal, d_input, None if self.input != "spectral" else pack(dchi))
        imp = self.impacts(m, mu)
        if self.input == "spectral":
            # an impact of pair p moves E[zᵣcⱼ] as it moves E[zᵣzₛ]: by the regression of cⱼ on the
            # pair's (x, ẋ) at the impact, Cov(cⱼ, (x, ẋ)ₚ) S⁻¹ (ν⟨J⟩λ, ν⟨J(V − μ_ẋ)⟩) = (χₚⱼ − χₚ₊₁ⱼ)·wₚ
            def jump(c):
                tj = jnp.einsum("pja,pa->pj", c[:-1] - c[1:], imp["weight"])
                zero_j = jnp.zeros((1, tj.shape[1]), tj.dtype)
                return (jnp.concatenate([zero_j, tj]) - jnp.concatenate([tj, zero_j])) / s.mass[:, None]

            dchi = tuple(d.at[:, :, 1].add(jump(c)) for c, d in zip(chi, dchi))
        inv_m = 1.0 / s.mass
        zero = jnp.zeros((1, 2))
        # The jump of oscillator r's velocity in an impact of pair r is −J/m_r, of pair r−1 +J/m_r.
        yy = imp["y"]  # [j + b, p]
        t1 = []
        for k in range(-b, b + 1):
            left = jnp.concatenate([yy[k + b], zero])  # pair r, s = r + k
            right = jnp.concatenate([zero, yy[k + b + 1]])  # pair r − 1, s = r + k
            t1.append(_outer_v(inv_m, right - left))
        t1 = jnp.stack(t1)
        dm = dm + t1 + flip(t1, b)
        j2 = imp["j2"]
        vv0 = pair.to_oscillators(j2, j2) * inv_m**2
        dm = dm.at[b, :, 1, 1].add(vv0)
        if b >= 1:
            cross = -j2 * inv_m[:-1] * inv_m[1:]
            dm = dm.at[b + 1, :-1, 1, 1].add(cross).at[b - 1, 1:, 1, 1].add(cross)
        kick = pair.to_oscillators(-imp["j1"], imp["j1"]) * inv_m
        dmu = dmu.at[:, 1].add(kick)
        return MomentState(dm, dmu, imp["loss"], d_internal, d_input, None if self.input != "spectral" else pack(dchi))

    def _spectral_input(self, t, cross: Array) -> tuple[Array, Array, Array]:
        """The input term Qᵣₛ = −e_v E[aᵣzₛᵀ] − E[zᵣaₛ]e_vᵀ from the cross-moments and their free rate.

        With aᵣ(t) = eᵣ(t) Re Σⱼ cⱼ e^{iωⱼ(t − τᵣ)} (eᵣ the envelope at base r) and χᵣⱼ = E[zᵣcⱼ]e^{iωⱼt}:
        E[zᵣaₛ] = eₛ Re Σⱼ χᵣⱼ e^{−iωⱼτₛ}, and dχᵣⱼ/dt = (Aᵣ + iωⱼ)χᵣⱼ − e_v eᵣ σⱼ² e^{iωⱼτᵣ} (+ the
        impacts). Real arithmetic on (re, im); returns Q (band storage), χ as (re, im) and its free
        rate."""
        s, b, n = self.scene, self.bandwidth, self.scene.n
        re, im = cross[..., 0], cross[..., 1]  # (n, w, 2)
        e = jnp.ones(n) if isinstance(s.envelope, Stationary) else s.envelope(t - arrival_delays(s))
        cos, sin = self.lag[..., 0], self.lag[..., 1]  # cos ωⱼτᵣ, sin ωⱼτᵣ: e^{−iωⱼτᵣ} = cos − i sin
        # P[r, a, s] = E[(zᵣ)ₐ aₛ]: one product over the nodes for every pair of oscillators
        p = (jnp.einsum("rja,sj->ras", re, cos) + jnp.einsum("rja,sj->ras", im, sin)) * e[None, None, :]
        rows = np.arange(n)
        blocks = []
        for k in range(-b, b + 1):
            other = np.clip(rows + k, 0, n - 1)
            inside = jnp.asarray((rows + k >= 0) & (rows + k < n))[:, None]
            p_rs = jnp.where(inside, p[rows, :, other], 0.0)  # E[z_r a_{r+k}]
            p_sr = jnp.where(inside, p[other, :, rows], 0.0)  # E[z_{r+k} a_r]
            zero = jnp.zeros_like(p_rs)
            # −e_v ⊗ E[aᵣ zₛ] (the v row) − E[zᵣ aₛ] ⊗ e_v (the v column)
            blocks.append(-jnp.stack([jnp.stack([zero[:, 0], p_rs[:, 0]], -1),
                                      jnp.stack([p_sr[:, 0], p_sr[:, 1] + p_rs[:, 1]], -1)], -2))
        q = jnp.stack(blocks)
        omega = self.nodes[None, :, None]
        d_re = jnp.einsum("rab,rjb->rja", self.drift, re) - omega * im
        d_im = jnp.einsum("rab,rjb->rja", self.drift, im) + omega * re
        force = e[:, None] * self.node_weights[None, :]  # eᵣσⱼ², times e^{iωⱼτᵣ} = cos + i sin
        d_re = d_re.at[:, :, 1].add(-force * cos)
        d_im = d_im.at[:, :, 1].add(-force * sin)
        return q, (re, im), (d_re, d_im)

    def negative_variance(self, y: MomentState) -> tuple[float, str]:
        """The most negative variance of the state(s) ``y`` (an oscillator's ⟨u²⟩ or ⟨u̇²⟩, a pair's
        ⟨x²⟩ or ⟨ẋ²⟩), relative to the largest of its kind, and which one it is: a second moment must
        be positive semi-definite, and one that is not has left the model's domain."""
        b = self.bandwidth
        diag = np.asarray(y.second_moment[..., b, :, :, :])
        worst, where = 0.0, ""
        for i, kind in ((0, "displacement"), (1, "velocity")):
            values = diag[..., i, i]
            scale = float(np.max(np.abs(values))) or 1.0
            k = int(np.argmin(values.min(axis=tuple(range(values.ndim - 1))) if values.ndim > 1 else values))
            v = float(np.min(values)) / scale
            if v < worst:
                worst, where = v, f"oscillator {k + 1}'s {kind} variance"
        if self.scene.n > 1 and b >= 1:
            for value, kind in zip(self.relative_moments(y), ("relative displacement", "relative velocity")):
                value = np.asarray(value)
                scale = float(np.max(np.abs(value))) or 1.0
                k = int(np.argmin(value.min(axis=tuple(range(value.ndim - 1))) if value.ndim > 1 else value))
                v = float(np.min(value)) / scale
                if v < worst:
                    worst, where = v, f"pair {k + 1}-{k + 2}'s {kind} variance"
        return worst, where

    def domain_margin(self, y: MomentState) -> Float[Array, ""]:
        """The most negative variance of the single state ``y``, relative to the largest of its
        kind, as :meth:`negative_variance` (0 where every variance is ≥ 0), but traceable: the
        compiled solves check the domain on the device."""
        b = self.bandwidth
        diag = y.second_moment[b]
        values = [diag[:, 0, 0], diag[:, 1, 1]]
        if self.scene.n > 1 and b >= 1:
            values += list(self.relative_moments(y))
        worst = jnp.asarray(0.0)
        for v in values:
            scale = jnp.max(jnp.abs(v))
            worst = jnp.minimum(worst, jnp.min(v) / jnp.where(scale > 0, scale, 1.0))
        return worst

    def error_weights(self) -> MomentState | None:
        """The weights of the step-size control (:class:`solvers.adaptive.WeightedRMS`): 1 for
        the moments, the mean and the accumulators; for a cross-moment χᵣⱼ its stationary size
        against the largest of oscillator r's (component by component), |χ*ᵣⱼ|/maxⱼ|χ*ᵣⱼ|, so that
        its error is held to the tolerance of the sum it enters (Qᵣₛ sums χ over the nodes), not of
        its own value: a node far off every resonance carries a small χ that oscillates at
        ωⱼ + ωᵣ, and resolving it to its own relative tolerance tripled the steps (3343 against
        2157 on the reference over 60 s; the works agree to 1e-10)."""
        if self.nodes is None:
            return None
        ones = jax.tree_util.tree_map(jnp.ones_like, self.initial_state())
        size = jnp.abs(self.node_weights[None, :, None] * _row_receptance(self.scene, self.nodes))  # |χ*| = σ²|h|
        top = jnp.max(size, axis=1, keepdims=True)
        weight = size / jnp.where(top > 0, top, 1.0)
        return eqx.tree_at(lambda y: y.cross, ones, jnp.stack([weight, weight], -1))

    def jacobian_sparsity(self) -> None:
        """No pattern: the Rosenbrock methods take the Jacobian dense (the model is not stiff)."""
        return None


CLOSURES = ("gaussian", "truncated", "soft")
IMPACTS = ("free", "restoring", "contact")
CROSSINGS = ("symmetric", "departing")
_DWELL_RESTITUTION = 0.05  # the least ε in the departures' dwell 1/ε (a near-plastic contact)
_SPEED_NODES = 32  # Gauss–Legendre nodes over the crossing speed for the speed-by-speed laws



@functools.lru_cache(maxsize=1)
def _contact_table() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """λ(κ, ζ) and j(κ, ζ) on a grid of s = κ/(1 + κ) ∈ [0, 0.99] and ζ ∈ [0, 4] (RK4 in NumPy, all
    lanes at once): the energy the contact takes over ½m_iV², and the contact force's impulse over
    m_iV, j = ∫max(D + 2ζD', 0) dt' = 1 − D'(exit) − κ t'(exit) (the springs give the rest of the rebound)."""
    s_grid = np.linspace(0.0, 0.99, 100)
    z_grid = np.linspace(0.0, 4.0, 81)
    kk, zz = np.meshgrid(s_grid / (1 - s_grid), z_grid, indexing="ij")
    d, p = np.zeros_like(kk), np.ones_like(kk)
    alive, exit_v, exit_t = np.ones(kk.shape, bool), np.zeros_like(kk), np.zeros_like(kk)
    dt, t = 1e-3, 0.0

    def acc(d, p):
        return -kk - np.where(d > 0, np.maximum(d + 2 * zz * p, 0.0), 0.0)

    while alive.any() and t < 60.0:
        k1d, k1p = p, acc(d, p)
        k2d, k2p = p + 0.5 * dt * k1p, acc(d + 0.5 * dt * k1d, p + 0.5 * dt * k1p)
        k3d, k3p = p + 0.5 * dt * k2p, acc(d + 0.5 * dt * k2d, p + 0.5 * dt * k2p)
        k4d, k4p = p + dt * k3p, acc(d + dt * k3d, p + dt * k3p)
        dn = d + dt / 6 * (k1d + 2 * k2d + 2 * k3d + k4d)
        pn = p + dt / 6 * (k1p + 2 * k2p + 2 * k3p + k4p)
        out = alive & (dn <= 0) & (t > 0)
        frac = d[out] / (d[out] - dn[out])
        exit_v[out] = p[out] + frac * (pn[out] - p[out])
        exit_t[out] = t + frac * dt
        alive &= ~out
        d, p = np.where(alive, dn, d), np.where(alive, pn, p)
        t += dt
    return 1.0 - exit_v**2, 1.0 - exit_v - kk * exit_t, s_grid, z_grid


def _dwell(big_phi, eps0, w, eps_v):
    """∫₀^∞ φ (1/ε(V) − 1) dV: the free impact's part in closed form (Φ(μ_c/s_c)(1/ε₀ − 1)), and for
    a law with ε(V) on the nodes (weights ``w``; ``None`` for the free impact) the rest there."""
    floor = lambda e: jnp.maximum(e, _DWELL_RESTITUTION)  # noqa: E731
    free = big_phi * (1.0 / floor(eps0) - 1.0)
    if eps_v is None:
        return free
    return free + jnp.sum(w * (1.0 / floor(eps_v) - 1.0 / floor(eps0)[:, None]), 1)


def _bilinear(which: int, kappa, zeta):
    *tables, s_grid, z_grid = _contact_table()
    s = jnp.clip(kappa / (1 + kappa), 0.0, s_grid[-1])
    z = jnp.clip(zeta, 0.0, z_grid[-1])
    fs = s / (s_grid[1] - s_grid[0])
    fz = z / (z_grid[1] - z_grid[0])
    i = jnp.clip(jnp.floor(fs).astype(int), 0, s_grid.size - 2)
    j = jnp.clip(jnp.floor(fz).astype(int), 0, z_grid.size - 2)
    a, c = fs - i, fz - j
    t = jnp.asarray(tables[which])
    return ((1 - a) * (1 - c) * t[i, j] + a * (1 - c) * t[i + 1, j] + (1 - a) * c * t[i, j + 1] + a * c * t[i + 1, j + 1])


def _loss_fraction(kappa, zeta):
    """λ(κ, ζ): the energy a contact held by the pair's springs takes, over ½m_iV² (§ 11.3)."""
    return _bilinear(0, kappa, zeta)


def _contact_impulse(kappa, zeta):
    """j(κ, ζ): the contact force's impulse over m_iV, 1 + ε for a free impact (κ = 0)."""
    return _bilinear(1, kappa, zeta)


INPUTS = ("equivalent", "spectral")

# The truncated-Gaussian closure: x ~ N(m, s²) cut at the gap, x ≤ Δ. α = (Δ − m)/s is found from
# the state's ratio (Δ − μ_x)/σ_x = h(α): a first guess by interpolation in a table of h over
# [_ALPHA_LO, _ALPHA_HI] (h is increasing, from 1 as α → −∞ to ∞), two Newton steps, and one more
# outside a stop_gradient that gives the derivative dα/dρ = 1/h'(α).
_ALPHA_LO, _ALPHA_HI, _TABLE = -8.0, 40.0, 2049


def _mills(alpha):
    """λ(α) = φ(α)/Φ(α), the inverse Mills ratio of the upper truncation."""
    return jnp.exp(-0.5 * alpha * alpha - 0.5 * jnp.log(2 * jnp.pi) - log_ndtr(alpha))


def _distance_ratio(alpha):
    """h(α) = (α + λ)/√(1 − αλ − λ²): (Δ − mean)/std of N(m, s²) truncated to x ≤ Δ."""
    lam = _mills(alpha)
    return (alpha + lam) / jnp.sqrt(1 - alpha * lam - lam * lam)


@functools.lru_cache(maxsize=1)
def _ratio_table() -> tuple[np.ndarray, np.ndarray]:
    alpha = np.linspace(_ALPHA_LO, _ALPHA_HI, _TABLE)
    with jax.ensure_compile_time_eval():
        return np.asarray(_distance_ratio(jnp.asarray(alpha))), alpha


def _newton(alpha, target):
    value, slope = jax.jvp(_distance_ratio, (alpha,), (jnp.ones_like(alpha),))
    return alpha - (value - target) / slope


def velocity_correlation_square_integral(drift: Float[Array, "2 2"], covariance: Float[Array, "2 2"]) -> Float[Array, ""]:
    """∫₀^∞ R(τ)² dτ, R(τ) = e_u̇ᵀ e^{Aτ} C e_u̇ the velocity's correlation of a linear oscillator
    with drift A (stable) and state covariance C: with x = C e_u̇, R² = (e_u̇ ⊗ e_u̇)ᵀ e^{(A ⊕ A)τ}
    (x ⊗ x), so the integral is −(e_u̇ ⊗ e_u̇)ᵀ (A ⊕ A)⁻¹ (x ⊗ x), A ⊕ A = A ⊗ I + I ⊗ A
    (``docs/model.md`` § 14.3)."""
    ev, eye = jnp.array([0.0, 1.0]), jnp.eye(2)
    x = covariance @ ev
    return -jnp.kron(ev, ev) @ jnp.linalg.solve(jnp.kron(drift, eye) + jnp.kron(eye, drift), jnp.kron(x, x))


def truncated_density(distance: Array, variance: Array) -> Array:
    """The density at the gap of the Gaussian truncated at the gap whose mean lies ``distance``
    (Δ − μ_x) below it with ``variance`` σ_x²: λ(α)/s, s² = σ_x²/(1 − αλ − λ²). It is the
    invariant density of the elastic impact oscillator (the Gibbs measure restricted to x ≤ Δ);
    for a gap far beyond σ_x it is the Gaussian's φ(λ/σ)/σ, at a gap at the mean it is 2.9 times
    that. A ratio below h(−8) (a mean at or beyond the gap) is held at α = −8."""
    sd = jnp.sqrt(variance)
    ratios, alphas = _ratio_table()
    target = jnp.clip(distance / sd, ratios[0], ratios[-1])
    t = jax.lax.stop_gradient(target)
    alpha = jnp.interp(t, ratios, alphas)
    alpha = jax.lax.stop_gradient(_newton(_newton(alpha, t), t))
    alpha = _newton(alpha, target)
    lam = _mills(alpha)
    return lam * jnp.sqrt(jnp.maximum(1 - alpha * lam - lam * lam, 0.0)) / sd


# Floors that keep the closure finite at rest (M = 0): the relative variances are floored at
# 10⁻²⁰ of the gap's scale (an impact rate of exp(−10²⁰/2), zero), the conditional variance of the
# crossing speed at 10⁻¹² of the relative velocity's (it vanishes only for a degenerate S).
_FLOOR = 1e-20
_CONDITIONAL_FLOOR = 1e-12
_DEFINITE = 1e-2
