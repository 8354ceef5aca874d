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
the gap that of a Gaussian cut at the gap (``closure="truncated"``) or uncut (``"gaussian"``),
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

__all__ = ["MomentState", "MomentBalance", "stationary_covariance", "QUADRATURE"]


class MomentState(eqx.Module):
    """The state of the second-moment model.

    ``second_moment[b + k, r]`` is the 2 × 2 block E[zᵣ zᵣ₊ₖᵀ] for k = −b … b (zero where r + k is
    outside the row), so each block is held twice (as (r, s) and, transposed, as (s, r));
    ``mean[r]`` is E[zᵣ]; the accumulators are those of the paper model's state.
    """

    second_moment: Float[Array, "... d n 2 2"]
    mean: Float[Array, "... n 2"]
    collision_work: Float[Array, "... n-1"]
    internal_work: Float[Array, "... n"]
    input_work: Float[Array, "... n"]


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
    cut at the gap, :func:`truncated_density`) or ``"gaussian"``. The restitution is that of a
    free two-mass impact on the Kelvin–Voigt contact (:func:`kelvin_voigt_restitution`).
    """

    scene: Scene
    stationary: Float[Array, "d n 2 2"]  # C_lin, the stationary covariance without contacts
    input_term: Float[Array, "d n 2 2"]  # Q = −(A C_lin + C_lin Aᵀ), once per model (every rate uses it)
    bandwidth: int = eqx.field(static=True)
    closure: str = eqx.field(static=True)

    def __init__(self, scene: Scene, bandwidth: int | None = None, stationary: Array | None = None,
                 closure: str = "truncated"):
        if closure not in CLOSURES:
            raise ValueError(f"closure: expected one of {', '.join(repr(c) for c in CLOSURES)}, got {closure!r}")
        self.closure = closure
        n = scene.n
        b = n - 1 if bandwidth is None else int(bandwidth)
        if b < 0:
            raise ValueError(f"bandwidth: must be >= 0, got {bandwidth!r}")
        b = min(b, n - 1)
        self.scene = scene
        self.bandwidth = b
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
        return MomentState(jnp.zeros((d, s.n, 2, 2)), jnp.zeros((s.n, 2)), jnp.zeros(s.n - 1), jnp.zeros(s.n), jnp.zeros(s.n))

    def energy(self, y: MomentState) -> Float[Array, "... n"]:
        """Eᵣ = ½kᵣ⟨uᵣ²⟩ + ½mᵣ⟨u̇ᵣ²⟩ (J), the mean oscillator energy."""
        s, b = self.scene, self.bandwidth
        diag = y.second_moment[..., b, :, :, :]
        return 0.5 * (s.stiffness * diag[..., 0, 0] + s.mass * diag[..., 1, 1])

    def relative_moments(self, y: MomentState) -> tuple[Array, Array]:
        """⟨xᵣ²⟩ and ⟨ẋᵣ²⟩ (raw second moments) of each pair's relative motion."""
        b = self.bandwidth
        if b < 1:
            raise ValueError("relative_moments: needs bandwidth >= 1")
        d0, d1 = y.second_moment[..., b, :, :, :], y.second_moment[..., b + 1, :-1, :, :]
        rel = d0[..., :-1, :, :] + d0[..., 1:, :, :] - d1 - jnp.swapaxes(d1, -1, -2)
        return rel[..., 0, 0], rel[..., 1, 1]

    def difference_energy(self, y: MomentState) -> Float[Array, "... n-1"]:
        """½m_iᵣ⟨ẋᵣ²⟩ + ½k_iᵣ⟨xᵣ²⟩ (J): the direct ensemble's difference energy, the
        counterpart of the paper's Ê."""
        s = self.scene
        xx, vv = self.relative_moments(y)
        return 0.5 * pair.interaction_mass(s.mass) * vv + 0.5 * pair.interaction_stiffness(s.stiffness) * xx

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
        if self.closure == "truncated":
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
        impulse = m_i * (1 + eps)  # J = m_i(1 + ε)V
        rate = density * i1
        j1 = density * impulse * i2  # ν⟨J⟩
        jv = density * impulse * (i3 - mean[:, 1] * i2)  # ν⟨J(V − μ_ẋ)⟩
        j2 = density * impulse**2 * i3  # ν⟨J²⟩
        loss = density * 0.5 * m_i * (1 - eps * eps) * i3  # ν⟨L⟩, L = ½m_iV²(1 − ε²)
        # E[z_s | x = Δ, ẋ = V] = μ_s + G_s S⁻¹ (λ, V − μ_ẋ): solve S w = (ν⟨J⟩λ, ν⟨J(V − μ_ẋ)⟩).
        det = cov[:, 0, 0] * cov[:, 1, 1] - cov[:, 0, 1] * cov[:, 1, 0]
        det = jnp.where(jnp.abs(det) > _FLOOR * sxx * svv, det, _FLOOR * sxx * svv)
        r1, r2 = j1 * level, jv
        w1 = (cov[:, 1, 1] * r1 - cov[:, 0, 1] * r2) / det
        w2 = (-cov[:, 1, 0] * r1 + cov[:, 0, 0] * r2) / det
        weight = jnp.stack([w1, w2], -1)  # (p, 2)
        mu_s = jnp.where(inside[..., None], mu[s_idx], 0.0)  # μ_{r+j}
        y = j1[None, :, None] * mu_s + jnp.einsum("jrab,rb->jra", g, weight)
        y = jnp.where(inside[..., None], y, 0.0)
        return {"rate": rate, "j1": j1, "j2": j2, "loss": loss, "y": y, "impact": density * 0.5 * m_i * i3}

    def pair_statistics(self, y: MomentState) -> dict[str, Array]:
        """Per pair at the state ``y`` (one time): the impact rate ν (1/s), the mean impact energy
        ½m_i⟨V²⟩ (J), the restitution ε, the collision work per impact (J) and the difference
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
            "restitution": self.restitution,
            "work_per_collision": per(imp["loss"]),
            "difference_energy": self.difference_energy(y),
        }

    def vector_field(self, t, y: MomentState, args=None) -> MomentState:
        """d/dt of the state (module docstring)."""
        s, b, n = self.scene, self.bandwidth, self.scene.n
        m = 0.5 * (y.second_moment + flip(y.second_moment, b))
        mu = y.mean
        q = self.input_term
        if not isinstance(s.envelope, Stationary):
            # uniformly modulated input (docs/model.md § 12.4): block (r, r + k) of the input term
            # scaled by e(t − τᵣ)·e(t − τᵣ₊ₖ), exact for modulated white noise
            e = s.envelope(t - arrival_delays(s))
            q = jnp.stack([q[b + k] * (e * shift(e, k))[:, None, None] for k in range(-b, b + 1)])
        dm = self._free_rate(m) + q
        dmu = jnp.einsum("rij,rj->ri", self.drift, mu)
        d_input = 0.5 * (s.stiffness * q[b, :, 0, 0] + s.mass * q[b, :, 1, 1])
        d_internal = self.damping * m[b, :, 1, 1]
        if n == 1:
            return MomentState(dm, dmu, jnp.zeros(0), d_internal, d_input)
        imp = self.impacts(m, mu)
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
        return MomentState(dm, dmu, imp["loss"], d_internal, d_input)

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

    def jacobian_sparsity(self) -> None:
        """No pattern: the Rosenbrock methods take the Jacobian dense (the model is not stiff)."""
        return None


CLOSURES = ("gaussian", "truncated")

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
