"""The collision-averaged power balance, eq. (1), as a smooth right-hand side in (Eᵣ, θ̂ᵣ).

The state holds the n oscillator energies, the n−1 difference phases and the work accumulators
(work in each contact, inside each oscillator, and put in by the base). Every joule that leaves an
oscillator is booked in exactly one accumulator, so input work = change of stored energy +
internal work + collision work holds as a linear invariant of the right-hand side; Runge–Kutta
steps keep it to round-off.

Which equation each line implements, and each choice where the paper leaves the model open, is
written out in ``docs/model.md``.
"""

from __future__ import annotations

import functools
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._relations import _collision as col
from .._relations import _energy as en
from .._relations import _oscillator as osc
from .._relations import _pair as pair
from .._direct._ground_motion import arrival_delays
from .._excitation._envelopes import Stationary, intensity
from .._excitation._spectra import WhiteNoise
from .._excitation._stationary import stationary_input_power
from .._scene import Scene
from .._relations._smooth import Regularisation, smooth_positive_part

__all__ = ["State", "PowerBalance", "PairTerms", "Rates", "row_sparsity"]

RateConvention = Literal["model", "printed"]


class State(eqx.Module):
    """The state of the power balance: the dynamic variables and the work accumulators."""

    energy: Float[Array, "... n"]  # Eᵣ (J), cycle-averaged oscillator energies
    phase: Float[Array, "... n-1"]  # θ̂ᵣ (rad), difference phases of the pairs
    collision_work: Float[Array, "... n-1"]  # work booked in contact r (J)
    internal_work: Float[Array, "... n"]  # work booked inside oscillator r (J)
    input_work: Float[Array, "... n"]  # work put into oscillator r by the base (J)
    # stored energy released by softening stiffnesses (J), scenes with damage only (docs/model.md § 14)
    released_work: Float[Array, "... n"] | None = None


class PairTerms(eqx.Module):
    """Per-pair quantities at one state (each of shape ``(n-1,)``)."""

    difference_energy: Float[Array, " p"]  # Ê (J), eq. (31b)/(63)
    collision_energy: Float[Array, " p"]  # T̂ = smooth max(Ê − Ŝ₀, 0) (J), eq. (36)
    impact_ratio_squared: Float[Array, " p"]  # β², eq. (35)
    contact_time: Float[Array, " p"]  # t_c (s), eq. (39)
    half_cycle_time: Float[Array, " p"]  # tᵣ (s), eq. (41)
    restitution: Float[Array, " p"]  # ε, eq. (43)
    loss: Float[Array, " p"]  # D̂ (J per collision), eq. (49)
    transfer: Float[Array, " p"]  # X (J per collision, r → r+1), eq. (59)


class Rates(eqx.Module):
    """What the printed scheme of §4 needs at one state; the adaptive solve uses only ``state``."""

    state: State  # d/dt of every state component (phase: the model's smooth θ̂ equation)
    difference_energy_loss: Float[Array, " p"]  # −dÊ/dt from collisions alone (W), eq. (65)
    half_cycle_time: Float[Array, " p"]  # tᵣ (s), eq. (41)
    difference_energy: Float[Array, " p"]  # Ê (J)


class PowerBalance(eqx.Module):
    """Eq. (1) for every oscillator of ``scene``, with the regularisation widths of
    ``regularisation``.

    ``phase_drift`` multiplies ω̂ in the drift of the difference phase: 1 is eq. (33), which the
    model uses; 2 is the printed eq. (64)–(65) (notes, table).

    """

    scene: Scene
    regularisation: Regularisation
    stationary_power: Float[Array, " n"]  # Pᵣ of the stationary excitation (W), once per model
    phase_drift: float = eqx.field(static=True)
    # the undamaged scene's energy_scale, held by the degraded view of `at` (None: computed)
    fixed_scale: Float[Array, " n-1"] | None = None

    def __init__(self, scene: Scene, regularisation: Regularisation | None = None, phase_drift: float = 1.0):
        self.scene = scene
        self.regularisation = Regularisation() if regularisation is None else regularisation
        self.phase_drift = phase_drift
        self.stationary_power = self._stationary_power()
        self.fixed_scale = None

    def at(self, y: State) -> "PowerBalance":
        """The model of the row as the state ``y`` has degraded it (``docs/model.md`` § 14): each
        property at its law's factor of the state's works; the input power (eq. 2 at the undamaged
        properties) and the regularisation scales (parameters, never the state) unchanged.
        Without damage, the model itself."""
        damage = self.scene.damage
        if damage is None:
            return self
        scene = damage.degraded(self.scene, y.internal_work, y.collision_work)
        return eqx.tree_at(lambda m: (m.scene, m.fixed_scale), self, (scene, self.energy_scale),
                           is_leaf=lambda x: x is None)

    def _stationary_power(self) -> Float[Array, " n"]:
        """Eq. (2), Pᵣ = mᵣG/4 in the band, for white noise; the exact stationary integral
        cᵣ∫G ω²|Hᵣ|² df for any other spectrum (``docs/model.md`` § 12.3: read at fᵣ, G(fᵣ) is up to
        25 % off at η = 0.2 on Kanai–Tajimi soil)."""
        s = self.scene
        if isinstance(s.spectrum, WhiteNoise):
            return osc.input_power(s.mass, self.omega, s.psd, s.band)
        return stationary_input_power(s)

    # -- constants ---------------------------------------------------------------------------
    @property
    def omega(self) -> Float[Array, " n"]:
        return osc.natural_frequency(self.scene.mass, self.scene.stiffness)

    @property
    def threshold(self) -> Float[Array, " n-1"]:
        """Ŝ₀ᵣ (J), eq. (34)."""
        return col.threshold_energy(pair.interaction_stiffness(self.scene.stiffness), self.scene.gap)

    @property
    def energy_scale(self) -> Float[Array, " n-1"]:
        """A typical energy of each pair (J), the scale of the phase width and the energy floor:
        the mean over the pair of the free steady energies Pᵣ/(ηᵣωᵣ) (no collisions). Where that
        is zero or infinite (neither oscillator excited, or one undamped) it is the mean of the
        row's finite, positive free steady energies, the energy that reaches the pair through
        the collisions of its neighbours; where the row has none (no excitation, no damping
        anywhere), the threshold Ŝ₀. It depends on the parameters only, never on the state (a
        degrading row keeps its undamaged scale, :meth:`at`).
        (``docs/model.md`` § 6: with Ŝ₀ as the scale of an unexcited pair beside excited ones,
        a 10⁻⁴ m gap made the phase width 10⁻¹² of the energies there, and the Jacobian's
        largest eigenvalue 7.6·10¹².)"""
        if self.fixed_scale is not None:
            return self.fixed_scale
        s = self.scene
        p = self.input_power()
        lam = s.loss_factor * self.omega
        damped = lam > 0
        free = jnp.where(damped, p / jnp.where(damped, lam, 1.0), jnp.inf)
        pair_free = 0.5 * (free[:-1] + free[1:])
        valid = jnp.isfinite(pair_free) & (pair_free > 0)
        usable = jnp.isfinite(free) & (free > 0)
        count = jnp.sum(usable)
        row = jnp.sum(jnp.where(usable, free, 0.0)) / jnp.maximum(count, 1)
        fallback = jnp.where(count > 0, row, self.threshold)
        return jnp.where(valid, jnp.where(valid, pair_free, 1.0), fallback)

    def input_power(self, t: Float[ArrayLike, ""] | None = None) -> Float[Array, " n"]:
        """Pᵣ(t) = e(t − τᵣ)² Pᵣ (W): the stationary input power under the envelope, each base
        reached τᵣ late (``docs/model.md`` § 12.4); without ``t``, the stationary Pᵣ."""
        s = self.scene
        if t is None or isinstance(s.envelope, Stationary):
            return self.stationary_power
        return self.stationary_power * intensity(s.envelope, t, arrival_delays(s))

    def initial_state(
        self,
        energy: Float[ArrayLike, " n"] | None = None,
        phase: Float[ArrayLike, " n-1"] | None = None,
    ) -> State:
        """At rest (E = 0) with the travelling-wave phases of eq. (66), unless given."""
        s = self.scene
        n = s.n
        e0 = jnp.zeros(n) if energy is None else jnp.broadcast_to(jnp.asarray(energy, float), (n,))
        th0 = (
            pair.initial_phase(self.omega, s.gap, s.wave_speed)
            if phase is None
            else jnp.broadcast_to(jnp.asarray(phase, float), (n - 1,))
        )
        z = jnp.zeros(n)
        return State(e0, th0, jnp.zeros(n - 1), z, z, None if s.damage is None else z)

    def released_work(self, y: State) -> Float[Array, "... n"]:
        """The stored energy released by softening stiffnesses (J; zero without damage)."""
        return jnp.zeros_like(y.internal_work) if y.released_work is None else y.released_work

    def energy(self, y: State) -> Float[Array, "... n"]:
        """Eᵣ (J), a state variable of this model."""
        return y.energy

    def difference_energy(self, energy: Float[Array, "... n"], phase: Float[Array, "... n-1"]) -> Float[Array, "... n-1"]:
        """Ê of every pair (J), eq. (31b)/(63); broadcasts over leading axes."""
        floor = self.regularisation.energy_floor * self.energy_scale
        return en.difference_energy(energy[..., :-1], energy[..., 1:], phase, floor)

    # -- the collision of each pair ------------------------------------------------------------
    def pair_terms(self, energy: Float[Array, " n"], phase: Float[Array, " n-1"]) -> PairTerms:
        s, reg = self.scene, self.regularisation
        m, k = s.mass, s.stiffness
        m_i = pair.interaction_mass(m)
        k_i = pair.interaction_stiffness(k)
        omega_i = pair.interaction_frequency(m, k)
        s0 = col.threshold_energy(k_i, s.gap)
        e_hat = en.difference_energy(energy[:-1], energy[1:], phase, reg.energy_floor * self.energy_scale)
        t_hat = smooth_positive_part(e_hat - s0, reg.onset_width * s0)
        beta2 = col.impact_ratio_squared(t_hat, s0)
        omega_hat_i = col.contact_frequency(omega_i, s.contact_stiffness, k_i)
        t_c = col.contact_time(col.max_contact_time(omega_hat_i), col.impact_strength_squared(beta2, s.contact_stiffness, k_i))
        t_r = col.half_cycle_time(omega_i, omega_hat_i, t_c)
        eta_i = pair.interaction_loss_factor(k, s.loss_factor)
        eta = col.combined_loss_factor(eta_i, k_i, s.contact_loss_factor, s.contact_stiffness)
        eps = col.restitution(eta, omega_hat_i, t_c)
        loss = col.collision_loss(t_hat, eps)
        x = col.energy_transfer(energy[:-1], energy[1:], m[:-1], m[1:], m_i, pair.mass_ratio(m), beta2, t_hat, eps)
        return PairTerms(e_hat, t_hat, beta2, t_c, t_r, eps, loss, x)

    def oscillator_cycle_time(self, half_cycle: Float[Array, " n-1"]) -> Float[Array, " n"]:
        """tᵣ + tᵣ₋₁ (s): oscillator r's cycle, a half cycle with each neighbour (eq. 1). An end
        oscillator has one neighbour; its other half cycle is free, π/ωᵣ (notes, item 1)."""
        free = jnp.pi / self.omega
        left = jnp.concatenate([free[:1], half_cycle])
        right = jnp.concatenate([half_cycle, free[-1:]])
        return left + right

    def collision_rate(self, half_cycle: Float[Array, " n-1"]) -> Float[Array, " n-1"]:
        """νᵣ (1/s), the one rate of collision r seen by both its oscillators (notes, item 2):
        the mean of the printed rates 1/(tᵣ₋₁ + tᵣ) and 1/(tᵣ + tᵣ₊₁) of the two oscillators. It
        equals both whenever they agree."""
        per_oscillator = 1.0 / self.oscillator_cycle_time(half_cycle)
        return 0.5 * (per_oscillator[:-1] + per_oscillator[1:])

    # -- the balance -----------------------------------------------------------------------------
    def rates(self, y: State, convention: RateConvention = "model", t: Float[ArrayLike, ""] | None = None) -> Rates:
        """Time derivatives of every state component, and what the printed scheme needs.

        ``convention="model"``: each collision at its one rate νᵣ (exact books). ``"printed"``:
        eq. (1) as printed, oscillator r sees both its collisions at 1/(tᵣ + tᵣ₋₁); the transfer
        then leaves one oscillator and enters the other at different rates, and the books do not
        close (the defect is what the printed form loses). ``t``: the time (s), for the input
        power of a modulated excitation. A scene with damage is taken at the state's degraded
        properties (:meth:`at`), and the stored energy its softening releases is booked on its own.
        """
        model = self.at(y)
        s, reg = model.scene, self.regularisation
        e, th = y.energy, y.phase
        omega = model.omega
        p = self.input_power(t)
        scale = self.energy_scale
        floor = reg.energy_floor * scale
        pt = model.pair_terms(e, th)

        if convention == "model":
            nu = model.collision_rate(pt.half_cycle_time)
            nu_left = nu_right = nu  # rate seen by oscillator r and by r+1
        elif convention == "printed":
            per_osc = 1.0 / model.oscillator_cycle_time(pt.half_cycle_time)
            nu_left, nu_right = per_osc[:-1], per_osc[1:]
            nu = 0.5 * (nu_left + nu_right)
        else:
            raise ValueError(f"convention: expected 'model' or 'printed', got {convention!r}")

        # Collision r: oscillator r gains −X − D̂/2, oscillator r+1 gains X − D̂/2 (eq. 59).
        collision_gain = pair.to_oscillators(
            nu_left * (-pt.transfer - 0.5 * pt.loss), nu_right * (pt.transfer - 0.5 * pt.loss)
        )
        hysteresis = osc.internal_dissipation(s.loss_factor, omega, e, pt.collision_energy, floor)
        d_energy = p - hysteresis + collision_gain

        # Booking (notes, item 3): D̂ leaves the oscillators once, through the gains above; the
        # share of Appendix A decides whether it is booked in the contact or inside them.
        k_i = pair.interaction_stiffness(s.stiffness)
        eta_i = pair.interaction_loss_factor(s.stiffness, s.loss_factor)
        c_share = col.contact_share(eta_i, k_i, s.contact_loss_factor, s.contact_stiffness)
        lost_left = 0.5 * nu_left * pt.loss
        lost_right = 0.5 * nu_right * pt.loss
        d_collision = c_share * (lost_left + lost_right)
        d_internal = hysteresis + pair.to_oscillators((1 - c_share) * lost_left, (1 - c_share) * lost_right)
        released = None
        if self.scene.damage is not None:
            # A stiffness falling at a given displacement releases ½u²|dk| of the stored energy,
            # ⟨½u²⟩ = E/(2k) over a cycle: −dE/dt = E k̇/(2k) = E f′Ẇ_int/(2f) (docs/model.md § 14).
            f_k, slope, _ = self.scene.damage.oscillator_factors(y.internal_work)
            released = -0.5 * e * slope / f_k * d_internal
            d_energy = d_energy - released

        # Difference phase (docs/model.md, "The phase equation"): Ê changes only by the drift of
        # θ̂ (eq. 33) and by the collision loss (eq. 65, dÊ = −D̂ per collision); the energies
        # changing at fixed Ê turn θ̂ through eq. (63). The 1/(s sin θ̂) of that turn is
        # regularised (notes, item 5).
        e_l, e_r = e[:-1], e[1:]
        root = jnp.sqrt(en.admissible_product(e_l, e_r, floor) + floor * floor)
        geo = root - floor
        ds_dl = 0.5 * e_r / root
        ds_dr = 0.5 * e_l / root
        cos_th, sin_th = jnp.cos(th), jnp.sin(th)
        e_hat_loss = nu * pt.loss
        forcing = -e_hat_loss - (0.5 - cos_th * ds_dl) * d_energy[:-1] - (0.5 - cos_th * ds_dr) * d_energy[1:]
        lever = geo * sin_th
        width = reg.phase_width * scale
        d_phase = self.phase_drift * pair.difference_frequency(omega) + forcing * lever / (lever * lever + width * width)

        dy = State(d_energy, d_phase, d_collision, d_internal, p, released)
        return Rates(dy, e_hat_loss, pt.half_cycle_time, pt.difference_energy)

    def pair_statistics(self, y: State) -> dict[str, Array]:
        """Per pair at the state ``y`` (one time), at this model's properties (a degrading scene:
        call it on ``self.at(y)``): the collision rate νᵣ (1/s), T̂ (J), ε, the transfer X (J), the
        contact time t_c (s), the work booked in the contact per collision (its share of D̂,
        Appendix A; J) and Ê (J) — the model's side of ``pb.validate``'s diagnostics."""
        s = self.scene
        terms = self.pair_terms(y.energy, y.phase)
        k_i = pair.interaction_stiffness(s.stiffness)
        eta_i = pair.interaction_loss_factor(s.stiffness, s.loss_factor)
        share = col.contact_share(eta_i, k_i, s.contact_loss_factor, s.contact_stiffness)
        return {
            "rate": self.collision_rate(terms.half_cycle_time),
            "impact": terms.collision_energy,
            "restitution": terms.restitution,
            "transfer": terms.transfer,
            "duration": terms.contact_time,
            "work_per_collision": share * terms.loss,
            "difference_energy": terms.difference_energy,
        }

    def vector_field(self, t: float, y: State, args: object = None) -> State:
        """dy/dt of the state, the smooth right-hand side integrated by the adaptive solvers."""
        return self.rates(y, "model", t).state

    def phase_relaxation_rate(self, y: State) -> Float[Array, " n-1"]:
        """−∂(dθ̂ᵣ/dt)/∂θ̂ᵣ at the state ``y`` (1/s): how fast each difference phase relaxes back to
        where eq. (63)'s turn pins it. A pinned phase relaxes at a rate ∝ 1/phase_width, far above
        the oscillators' frequencies; an explicit step is stable only while h·rate stays below
        about 3.5 (Tsit5), so that pair sets the step of an explicit solve (``docs/model.md`` § 8)."""

        def phase_rate(phase):
            return self.vector_field(0.0, State(y.energy, phase, y.collision_work, y.internal_work, y.input_work,
                                                y.released_work)).phase

        return -jnp.diagonal(jax.jacfwd(phase_rate)(y.phase))

    def error_weights(self) -> None:
        """Every component of the state weighs in the step-size control by its own size."""
        return None

    def jacobian_sparsity(self) -> np.ndarray:
        """Which state components each rate may depend on, over the flat state
        (``jax.flatten_util.ravel_pytree`` order: energy, phase, collision_work, internal_work,
        input_work): ``pattern[i, j]`` is True where d(rate i)/d(component j) can be non-zero.

        Every relation is local along the row. Put oscillator r at site r and pair r at site
        r + ½. Pair r's terms (eqs. 31–59) depend on Eᵣ, Eᵣ₊₁, θ̂ᵣ (within ½ of its site); its rate νᵣ
        on the half cycles of pairs r−1, r, r+1 (§ 4.3), so within 1½. dEᵣ/dt holds νᵣ₋₁ and νᵣ
        (within 2); dθ̂ᵣ/dt holds dEᵣ/dt and dEᵣ₊₁/dt (within 2½); the collision work of pair r
        holds νᵣ (1½); the internal work of oscillator r the same terms as dEᵣ/dt (2); the input
        work depends on nothing. No rate depends on a work accumulator, except on a scene with
        damage: there the properties of oscillator r follow its internal work (site r) and those
        of contact r its collision work (site r + ½), with the reach of the energy and the phase
        they sit beside, and the released work of oscillator r has the reach of its internal
        work. ``tests/test_balance.py`` checks the pattern against the Jacobian itself."""
        return row_pattern(self.scene.n, self.scene.damage is not None)


@functools.lru_cache(maxsize=32)
def row_pattern(n: int, degrading: bool = False) -> np.ndarray:
    """PowerBalance.jacobian_sparsity for a row of n oscillators (it depends on n and on whether
    the scene degrades alone), dense (read-only): :func:`row_pattern_sparse` as a boolean matrix."""
    pattern = row_pattern_sparse(n, degrading).toarray()
    pattern.setflags(write=False)
    return pattern


@functools.lru_cache(maxsize=32)
def row_pattern_sparse(n: int, degrading: bool = False):
    """The pattern of :meth:`PowerBalance.jacobian_sparsity` as a SciPy sparse matrix (CSR), built
    in time and memory linear in n: every component has a site along the row (oscillator r at r,
    pair r at r + ½) and a reach; rate i depends on the coupled components (energies and phases)
    whose sites lie within its reach. At n = 10⁴ the dense matrix would hold 2.5·10⁹ entries."""
    import scipy.sparse

    p = n - 1
    site = [np.arange(n), np.arange(p) + 0.5, np.arange(p) + 0.5, np.arange(n), np.arange(n)]
    reach = [np.full(n, 2.0), np.full(p, 2.5), np.full(p, 1.5), np.full(n, 2.0), np.full(n, -1.0)]
    if degrading:  # the released work, after the input work
        site.append(np.arange(n))
        reach.append(np.full(n, 2.0))
    site, reach = np.concatenate(site), np.concatenate(reach)
    # energies and phases; with damage also the collision and internal work the properties follow
    coupled = np.arange(n + p + (p + n if degrading else 0))
    order = coupled[np.argsort(site[coupled], kind="stable")]
    sorted_sites = site[order]
    lo = np.searchsorted(sorted_sites, site - reach, side="left")
    hi = np.searchsorted(sorted_sites, site + reach, side="right")
    counts = np.maximum(hi - lo, 0)
    rows = np.repeat(np.arange(site.size), counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    cols = order[np.repeat(lo, counts) + offsets]
    data = np.ones(rows.size, dtype=bool)
    return scipy.sparse.csr_array((data, (rows, cols)), shape=(site.size, site.size))


@functools.lru_cache(maxsize=32)
def row_sparsity(n: int, degrading: bool = False):
    """The Jacobian structure of a row of n oscillators (:meth:`PowerBalance.jacobian_sparsity`) as
    a :class:`solvers.Sparsity`, with its colouring and ordering, built once per row length: every
    solve of that length shares it (building it took 1.4 ms at n = 5, a quarter of a warm reference
    solve, and 0.3 s at n = 500)."""
    from solvers import Sparsity

    return Sparsity(row_pattern_sparse(n, degrading))
