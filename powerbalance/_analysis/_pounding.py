"""Will the buildings pound, and what gap avoids it? The probability that each pair touches at
least once by t1, from the contact-free relative motion (``docs/model.md`` § 13), the gap at
which that probability equals a target, and the code rules (ABS, SRSS, double difference)
computed from the same statistics."""

from __future__ import annotations

import dataclasses
import functools
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._excitation._envelopes import Stationary
from .._excitation._response import RelativeMotion, amplitudes, delayed_state, panel_count, relative_motion, undelayed_states
from .._relations._crossing import FIRST_PASSAGE_RULES, HAZARD_RULES, first_passage_hazard, upcrossing_rate
from .._relations._first_passage import Earlier, coarse_conditioning, coarse_times, earlier_point, first_passage_coarse
from .._scene import Scene, ValidityWarning, anonymous, check_horizon
from .._damage._damage import refuse_damage
from ._exported import served

__all__ = ["Pounding", "Separation", "SEPARATION_PARAMETERS", "gap_tradeoff", "pounding_probability", "probability_against_gap", "separation", "TIME_STEP"]

# The time step (s) of the hazard's integral ∫h dt (trapezoidal), for the probability and the
# separation's searches alike; the motion's moments are exact at each step (closed form, or exact
# steps of the envelope). The quadrature of the moments over the spectrum: 8 Gauss-Legendre nodes
# per panel and 16 equal panels, not the input power's 16 and 32. Measured: on the reference
# (60 s, p = 0.1) the required gaps and peaks with 0.1 s and 16 nodes, with 0.25 s, and with 8
# nodes agree to 5 digits; a probability moves by at most 1.2e-4 from 0.1 s to 0.25 s (reference,
# 30 s, p = 0.2), and by at most 2.4e-4 from the full quadrature's (Kanai-Tajimi, gaps 0.2 and
# 0.3 m), against a 95 % interval of ±0.02 on 2000 direct realisations. Resonance breakpoints
# at 4 levels, not 10 (on the presets the levels beyond 4ʲζ ≈ 1 fall outside the band and
# their panels carry no weight, only cost): against 10 levels the probabilities of 32 isolated
# pairs at 2.5 of their largest relative standard deviations (reference, Kanai-Tajimi rise-hold-decay, El Centro, rows
# 1001 and 1005; integral and Vanmarcke rules) move by at most 3e-6 (3 levels: 1e-6 and 7e-5
# with 6 nodes a panel; 6 nodes at 4 levels: 8e-4).
TIME_STEP = 0.25
# The time step (s) of the integral rule's grid (its two-time covariances). Measured on
# four isolated pairs (reference 3-4 at 0.238 m, a rise-hold-decay 1-2 at 0.13 m, rows 1001 and
# 1000): the probability at 0.5 / 0.25 / 0.125 / 0.0625 s is 0.857 / 0.847 / 0.836 / 0.836,
# 0.689 / 0.643 / 0.631 / 0.631, 0.819 / 0.822 / 0.821 / 0.821, 0.559 / 0.533 / 0.530 / 0.530:
# converged to 2e-4 at 0.125 s (the kernel's rise within a period after a crossing is what a
# coarser grid misses).
INTEGRAL_STEP = 0.125
# The integral rule's equation is imposed at every grid time for the first INTEGRAL_DENSE seconds
# and at every INTEGRAL_STRIDE-th (0.5 s) after, its integral over earlier times still on the
# whole grid, the share g = f/ν⁺ of first crossings linear between (docs/model.md § 13.2): at
# 60 s 133 of the 481 rows, a quarter of the whole grid's joint rates and 0.37 of its covariance
# products. Measured against the whole grid on four pairs (reference 1-2 and 3-4, a
# rise-hold-decay 1-2, El Centro 2-3) at t1 = 1, 2, 4, 6, 10, 20, 40 (and 60) s and 1.5, 2, 3σ:
# P(t1) within 1.1e-3 and the history within 1.6e-3, largest at 1.5σ and 4-10 s (the stride
# begins while the motion still builds up); at 2σ within 3.7e-4 and 4.7e-4. Interpolating f
# instead of g, P(t1) was off by up to 0.07 at t1 = 1 s (f rises with ν⁺ from rest); g without
# the dense start, by up to 2.8e-3 at 2 s.
INTEGRAL_STRIDE = 4
INTEGRAL_DENSE = 2.0
POUNDING_QUADRATURE = {"GL_NODES": 8, "PEAK_LEVELS": 4, "UNIFORM_PANELS": 16}
# The scene fields the pounding statistics can be differentiated in (``wrt=`` of ``separation`` and
# ``pounding_probability``): the oscillators', the gaps, the wave speed and the input level. (The
# band and the spectrum's and envelope's own parameters also set the motion, but are not offered;
# the contacts' values do not enter the contact-free motion.)
SEPARATION_PARAMETERS = ("mass", "stiffness", "loss_factor", "gap", "wave_speed", "psd")
# The integral rule's: a tabulated spectrum's panels merged eight into one (a record's fitted
# spectrum has 250 breakpoints, 8 nodes each: most of the nodes, and of the two-time covariances'
# cost; other spectra keep their few breakpoints). Measured on El Centro at 40 s: the integral rule's probabilities at 1.5-3.5 relative
# standard deviations move by at most 1e-5 and its required gaps by 1e-5 (relative), while its
# separation runs 4 times faster; Vanmarcke's probabilities move by up to 1.5e-3 (its λ₁ is the
# sensitive part), so the hazard rules keep every breakpoint.
INTEGRAL_QUADRATURE = dict(POUNDING_QUADRATURE, SPECTRUM_STRIDE=8)
# The public functions' programs take the nodes of the panels of nonzero width only, their count
# rounded up to a multiple of PANEL_BUCKET (each multiple its own compiled program; a sweep
# passes the largest of its scenes' counts, so that one program serves every lane): on the
# presets, whose rows repeat two buildings, 37-49 of 56-89 panels carry weight. The values are
# the sums over every panel but for the order of their terms (required gaps and probabilities
# equal to 2e-16); warm separations take 0.60-0.77 of the time with every panel on the presets,
# 0.96 on a generated row of five different buildings (same process, alternating). Derivatives
# in the oscillators' or the band's values need every panel (``panels=None``): an edge that
# coincides with another moves apart from it, and the panel it opens is left out.
PANEL_BUCKET = 4


def _quadrature(rule: str, panels: int | None = None) -> dict:
    q = POUNDING_QUADRATURE if rule in HAZARD_RULES else INTEGRAL_QUADRATURE
    return q if panels is None else dict(q, PANELS=panels)


@functools.partial(jax.jit, static_argnames=("rule",))
def _panel_count(scene, rule):
    return panel_count(scene, _quadrature(rule))


def _panels(bare: Scene, rule: str, at_least: int = 0) -> int:
    """The panels of the programs of ``rule`` for the scene (:func:`_bare`): its count of
    panels of nonzero width, rounded up to a multiple of PANEL_BUCKET, or ``at_least`` if more
    (panels of zero width then fill it)."""
    count = int(served("pounding.panels", _panel_count, {"scene": bare}, {"rule": rule}))
    return max(-(-count // PANEL_BUCKET) * PANEL_BUCKET, int(at_least))


@dataclasses.dataclass(frozen=True)
class Pounding:
    """The pounding probability of each pair by each time of ``ts``: ``probability`` (T, n−1),
    at least one contact of pair r by t; ``mean_contacts`` (T, n−1), the mean number of
    up-crossings of the gap by the contact-free relative motion (the mean number of contacts
    while they are rare); ``rule`` the first-passage rule; ``motion`` the moments it used."""

    scene: Scene
    ts: np.ndarray
    probability: np.ndarray
    mean_contacts: np.ndarray
    rule: str
    motion: RelativeMotion
    # dP(t1)/d(field) of each field asked for (``pounding_probability(..., wrt=...)``): (n−1, *field's shape)
    derivatives: dict[str, np.ndarray] | None = None

    @property
    def final(self) -> np.ndarray:
        """The probability by t1 of each pair."""
        return self.probability[-1]


def _check(scene, t1, rule):
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a powerbalance.Scene, got {type(scene).__name__}")
    check_horizon(t1)
    refuse_damage(scene, "the pounding statistics (of the contact-free row, whose properties are constant)")
    if rule not in FIRST_PASSAGE_RULES:
        raise ValueError(f"rule: expected one of {', '.join(FIRST_PASSAGE_RULES)}, got {rule!r}")
    if scene.n < 2:
        raise ValueError(f"scene: a row of n = {scene.n} has no pair to pound")
    if np.any(np.asarray(scene.loss_factor) <= 0):
        raise ValueError("loss_factor: the contact-free response needs every oscillator damped, got "
                         f"{np.asarray(scene.loss_factor).tolist()!r}")


def _bare(scene: Scene) -> Scene:
    """The scene as its statistics see it: anonymous (:func:`anonymous`), and without the record
    a recorded motion was fitted from (it enters through its fitted spectrum and envelope, which
    are kept; the record is a static field, so the compiled programs would be one per record, and
    the store keeps no program whose key would hold its shortened repr).
    What the programs are called with, from the command line's store (:func:`._exported.served`:
    a new process skips their tracing) or traced."""
    if scene.record is None:
        return anonymous(scene)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidityWarning)  # already said when it was built
        return scene.replace(name="scene", record=None)


def _times(t1: float, step: float | None = None) -> np.ndarray:
    steps = max(8, int(np.ceil(t1 / (TIME_STEP if step is None else step))))
    return np.linspace(0.0, float(t1), steps + 1)


def _grid(t1: float, rule: str) -> np.ndarray:
    """The times of a rule's hazard integral, or of its integral equation."""
    return _times(t1, INTEGRAL_STEP if rule not in HAZARD_RULES else None)


def _two_time(z, zv, rows, weights):
    """The moments of :func:`coarse_conditioning` of a motion x = Σ Re(zξ), ẋ = Σ Re(zᵥξ) over
    independent complex Gaussians ξ with E|ξ|² = 2·``weights`` (the random phases of § 13.1),
    from its node amplitudes z, zᵥ (T, W) with the phase e^{iωt} of two-time covariances:
    E[x²], E[ẋ²], E[xẋ] (T), and E[x(t_c)x(tⱼ)], E[x(t_c)ẋ(tⱼ)], E[ẋ(t_c)x(tⱼ)],
    E[ẋ(t_c)ẋ(tⱼ)] (C, T) between the coarse times ``rows`` and the grid (real products: a
    complex one is slower on the CPU). The weights multiply one factor of each product, not √w
    both: a panel of zero width (two breakpoints at one frequency) has w = 0 and a finite
    derivative, which √w turned into 0·∞."""
    zr, zi, vr, vi = jnp.real(z), jnp.imag(z), jnp.real(zv), jnp.imag(zv)
    var, vvar, own = ((a * b + c * d) @ weights for a, b, c, d in ((zr, zr, zi, zi), (vr, vr, vi, vi), (zr, vr, zi, vi)))
    x, v = jnp.concatenate([zr, zi], 1), jnp.concatenate([vr, vi], 1)
    k = jnp.asarray(rows)
    both = jnp.concatenate([weights, weights])
    xw, vw = x[k] * both, v[k] * both
    return var, vvar, own, xw @ x.T, xw @ v.T, vw @ x.T, vw @ v.T


def _earlier(z, zv, weights, var, vvar, dt) -> Earlier:
    """The earlier points of the qualified kernel (:class:`Earlier`) of the motion of node
    amplitudes z, zᵥ and ``weights`` (:func:`_two_time`), its moments from W's own amplitudes
    (the Hermite combination of the rows k and k + 1: gathers, and three sums over the nodes)."""
    k, h, ok = earlier_point(var, vvar, dt)
    zw = h[:, :1] * z[k] + h[:, 1:2] * zv[k] + h[:, 2:3] * z[k + 1] + h[:, 3:] * zv[k + 1]
    real = lambda a, b: (jnp.real(a) * jnp.real(b) + jnp.imag(a) * jnp.imag(b)) @ weights
    return Earlier(k, h, ok, real(zw, z), real(zw, zv), real(zw, zw))


def _probability_of(z, zv, dt, weights, qualified=True):
    """level ↦ P(first up-crossing of level by each time) of the motion of node amplitudes z, zᵥ
    and ``weights`` (:func:`_two_time`) by the integral equation at the coarse times of ``INTEGRAL_STRIDE`` and
    ``INTEGRAL_DENSE`` (:func:`first_passage_coarse`), its kernel qualified (rule ``"integral"``) or
    Rice's joint rate alone (``"madsen_krenk"``): its two-time covariances and their level-free
    conditioning computed once, for every level asked."""
    rows = coarse_times(z.shape[0], INTEGRAL_STRIDE, int(np.ceil(INTEGRAL_DENSE / dt)))
    var, vvar, own, *two = _two_time(z, zv, rows, weights)
    earlier = _earlier(z, zv, weights, var, vvar, dt) if qualified else None
    given, q = coarse_conditioning(var, vvar, own, *two, rows, earlier)

    def probability(level):
        return first_passage_coarse(level, given, upcrossing_rate(level, var, vvar, own), dt, rows, q)

    return probability


def _integral_probability(level, z, zv, dt, weights, qualified=True):
    """:func:`_probability_of` at one level."""
    return _probability_of(z, zv, dt, weights, qualified)(level)


def _phase(ts_np, w):
    """e^{iωt} (T, W): what turns node amplitudes into those of two-time covariances."""
    return jnp.exp(1j * jnp.asarray(ts_np)[:, None] * w[None, :])


def _weighted(scene, ts_np, panels=None):
    """Every oscillator's node amplitudes (T, W, n) of displacement and velocity, with the phase
    e^{iωt} of two-time covariances, under the scene's delays, and the nodes' weights (W,), on
    the integral rule's quadrature (``panels``: :func:`_panels`, or every panel)."""
    w, weights, disp, vel = amplitudes(scene, ts_np, quadrature=_quadrature("integral", panels))
    phase = _phase(ts_np, w)[..., None]
    return disp * phase, vel * phase, weights


@functools.partial(jax.jit, static_argnames=("t1", "rule", "panels"))
def _probability(scene, t1, rule, panels=None):
    ts_np = _grid(t1, rule)  # concrete: the moments are stepped exactly on them
    motion = relative_motion(scene, ts_np, quadrature=_quadrature(rule, panels))
    ts = jnp.asarray(ts_np)
    level = scene.gap[None, :]
    rate = upcrossing_rate(level, motion.relative_variance, motion.relative_velocity_variance,
                           motion.relative_displacement_velocity)
    dt = jnp.diff(ts)[:, None]
    cumulative = lambda h: jnp.concatenate([jnp.zeros((1, h.shape[1])), jnp.cumsum(0.5 * (h[1:] + h[:-1]) * dt, 0)])
    if rule in HAZARD_RULES:
        hazard = first_passage_hazard(level, motion.relative_variance, motion.relative_velocity_variance,
                                      motion.relative_displacement_velocity, motion.relative_moment1, rule)
        return -jnp.expm1(-cumulative(hazard)), cumulative(rate), motion
    disp, vel, weights = _weighted(scene, ts_np, panels)

    def pair(r):
        z = disp[:, :, r] - disp[:, :, r + 1]
        zv = vel[:, :, r] - vel[:, :, r + 1]
        return _integral_probability(scene.gap[r], z, zv, float(ts_np[1] - ts_np[0]), weights, rule == "integral")

    probability = jax.lax.map(pair, jnp.arange(scene.n - 1)).T  # one traced pair for all
    return probability, cumulative(rate), motion


def pounding_probability(scene: Scene, t1: float, *, rule: str = "integral",
                         wrt: tuple[str, ...] | list[str] | str | None = None) -> Pounding:
    """The probability that each pair of ``scene`` touches at least once by ``t1`` (s), from the
    contact-free relative motion δᵣ = uᵣ − uᵣ₊₁ from rest (its variances under the scene's
    spectrum, envelope and travelling wave, exact) and a first-passage ``rule`` over the gap
    Δᵣ: ``"integral"`` (default: the integral equation of the first-passage density, its kernel
    the rate of a later up-crossing given one at s with the motion below the gap a mean period
    before s, from the motion's two-time covariances, on a ``INTEGRAL_STEP`` grid, imposed at
    coarse times, ``INTEGRAL_STRIDE``), ``"madsen_krenk"`` (the same equation with Rice's joint
    rate of up-crossings alone as its kernel: about half the cost), or a hazard of the moments
    at each time alone, ``"vanmarcke"`` (crossings of a narrow-band motion come in clumps) or
    ``"poisson"`` (independent crossings). ``docs/model.md`` § 13.2 gives all four and what the
    direct simulation supports: on 258 isolated pairs' gaps the integral rule is within 0.03 of
    8000 Gaussian direct realisations on all 258 (largest miss 0.022), ``"madsen_krenk"`` on
    250, Vanmarcke's on 182, Poisson's on 125; on 72 gaps of four rows held out, the integral
    rule on all 72 (largest miss 0.027), ``"madsen_krenk"`` on 62. A recorded motion enters
    through its fitted spectrum and envelope (the ensemble it stands for).

    ``wrt``: scene fields of :data:`SEPARATION_PARAMETERS`; then ``Pounding.derivatives[field]``
    holds dPᵣ(t1)/d(field) for every pair (rows) and entry of the field (columns), by reverse
    mode through the same computation (every quadrature panel): the derivatives of these very
    probabilities, whose moments under a modulated envelope are stepped with the delay (the
    separation's searches shift the undelayed states instead, § 13.3). A pair's own gap moves
    both the level and the delay across it. Where two buildings of the row are the same the
    quadrature has a kink in their values and the derivative is a one-sided one
    (``docs/model.md`` § 13.4)."""
    return _pounding_probability(scene, t1, rule, wrt=_derivative_names(wrt))


def _pounding_probability(scene: Scene, t1: float, rule: str, at_least: int = 0, wrt: tuple[str, ...] = ()) -> Pounding:
    """:func:`pounding_probability` on at least ``at_least`` panels (:func:`_panels`)."""
    _check(scene, t1, rule)
    bare = _bare(scene)
    probability, mean, motion = served("pounding.probability", _probability, {"scene": bare},
                                       {"t1": float(t1), "rule": rule, "panels": _panels(bare, rule, at_least)})
    derivatives = None
    if wrt:
        values = {name: jnp.asarray(getattr(bare, name), float) for name in wrt}
        derivatives = _finite_derivatives("pounding_probability", _probability_jacobian(bare, float(t1), values, rule))
    return Pounding(scene, _grid(float(t1), rule), np.asarray(probability), np.asarray(mean), rule, motion, derivatives)


def _with_fields(scene, fields: dict):
    """``scene`` with the named fields set to the (traced) values of ``fields``."""
    names = tuple(fields)
    return eqx.tree_at(lambda s: tuple(getattr(s, k) for k in names), scene, tuple(fields[k] for k in names))


def _finite_derivatives(what: str, derivatives: dict) -> dict:
    """The derivatives as NumPy arrays, or a one-line error naming the first field with a
    non-finite one."""
    out = {k: np.asarray(v) for k, v in derivatives.items()}
    for name, d in out.items():
        if not np.all(np.isfinite(d)):
            raise FloatingPointError(f"{what}: d/d({name}) is not finite ({d.tolist()!r})")
    return out


@functools.partial(jax.jit, static_argnames=("t1", "rule"))
def _probability_jacobian(scene, t1, values, rule):
    """dPᵣ(t1)/d(field) for the fields of ``values``: (n−1, field's shape) each, by reverse mode
    (one pass a pair, every panel)."""
    return jax.jacrev(lambda fields: _probability(_with_fields(scene, fields), t1, rule)[0][-1])(values)


@dataclasses.dataclass(frozen=True)
class Separation:
    """Per pair (n−1,): ``required_gap``, the gap at which the pounding probability by t1 equals
    ``probability``; beside it the code rules from the peak displacements ``peak`` (n,) (the
    level each oscillator's own displacement exceeds with that probability by t1, the same
    first-passage rule) and the correlation ``correlation`` of neighbours at t1: ``abs_rule``
    uᵣ + uᵣ₊₁, ``srss_rule`` √(uᵣ² + uᵣ₊₁²), ``double_difference_rule``
    √(uᵣ² + uᵣ₊₁² − 2ρuᵣuᵣ₊₁)."""

    scene: Scene
    t1: float
    probability: float
    rule: str
    required_gap: np.ndarray
    peak: np.ndarray
    correlation: np.ndarray
    abs_rule: np.ndarray
    srss_rule: np.ndarray
    double_difference_rule: np.ndarray
    # d(required_gap)/d(field) of each field asked for (``separation(..., wrt=...)``): (n−1, *field's shape)
    derivatives: dict[str, np.ndarray] | None = None

    def table(self) -> str:
        lines = [f"{'pair':>6} {'required gap (m)':>17} {'ABS':>10} {'SRSS':>10} {'double diff.':>13} {'rho':>7}"]
        for r in range(len(self.required_gap)):
            lines.append(f"{f'{r + 1}-{r + 2}':>6} {self.required_gap[r]:>17.4g} {self.abs_rule[r]:>10.4g} "
                         f"{self.srss_rule[r]:>10.4g} {self.double_difference_rule[r]:>13.4g} {self.correlation[r]:>7.3f}")
        return "\n".join(lines)

    def derivative_table(self) -> str:
        """d(required gap)/d(field) of every pair (rows) and entry of the field (columns), one block a field."""
        blocks = []
        for name, d in (self.derivatives or {}).items():
            d = np.atleast_2d(np.asarray(d).T).T  # (pairs, entries); a scalar field: one column
            head = [f"{name}[{j + 1}]" if d.shape[1] > 1 else name for j in range(d.shape[1])]
            lines = [f"d(required gap)/d({name})", f"{'pair':>6} " + " ".join(f"{h:>13}" for h in head)]
            lines += [f"{f'{r + 1}-{r + 2}':>6} " + " ".join(f"{x:>13.4g}" for x in d[r]) for r in range(d.shape[0])]
            blocks.append("\n".join(lines))
        return "\n\n".join(blocks)

    def to_dict(self) -> dict:
        return {
            "scene": self.scene.name, "t1": self.t1, "probability": self.probability, "rule": self.rule,
            "required_gap": self.required_gap.tolist(), "peak": self.peak.tolist(), "correlation": self.correlation.tolist(),
            "abs": self.abs_rule.tolist(), "srss": self.srss_rule.tolist(), "double_difference": self.double_difference_rule.tolist(),
            **({} if self.derivatives is None else {"derivatives": {k: np.asarray(v).tolist() for k, v in self.derivatives.items()}}),
        }


def _survival_log(level, var, vvar, dv, m1, ts, rule):
    """−log P(no up-crossing of ``level`` by t1) = ∫h dt, per column."""
    h = first_passage_hazard(level, var, vvar, dv, m1, rule)
    return jnp.sum(0.5 * (h[1:] + h[:-1]) * jnp.diff(ts)[:, None], 0)


def _root(excess, hi):
    """The root of ``excess`` (positive near 0, negative at ``hi``) by the Illinois method (regula
    falsi that halves the weight of an end kept twice) over [1e-5·hi, hi] (not 0: Vanmarcke's
    hazard is 0/0 there), ``ROOT_ITERATIONS`` iterations on x = level², where log ∫h dt is
    nearly linear; vectorised over the leading axis of ``hi`` (:func:`_search`)."""
    return _search(excess, hi)


def _secant(x0, e0, x1, e1):
    """The secant step's root; NaN where the two excesses are equal and not zero (no slope)."""
    flat = (e1 == e0) & (e1 != 0)
    return jnp.where(flat, jnp.nan, x1 - e1 * (x1 - x0) / jnp.where(e1 == e0, 1.0, e1 - e0))


# The integral rule's searches: the largest |excess| (the log of −log P(no contact), see
# :func:`_integral_excess`) at the last of SECANT_STEPS evaluations with which its secant root
# is still taken (where the last two also agree to SECANT_LAST·SECANT_SETTLED); beyond, or where
# a step leaves the plausible range or has no slope, the whole range.
SECANT_TRUST = 0.05
SECANT_LAST = 100.0
# The secant root's own error: about c|e₀e₁| with c ≈ 0.015 (the excess nearly linear in
# level²; measured on the reference's 4 pairs and 5 peaks at 60 s: e₀ = 5e-3-0.14, e₁ = 1e-4-6e-3,
# then |e₂| = 4e-9-9e-6). Below SECANT_SETTLED the search ends there (P at the root measured
# within 5e-7 of the target on the reference at 6 s and 1e-10 at 60 s); above, a third
# evaluation and a second secant step follow.
SECANT_SETTLED = 1e-5
# the most evaluations of the Newton-and-secant chain before the whole range
SECANT_STEPS = 4
# Along a row each search starts from what the last one found (docs/model.md § 13.3): the range
# of a Vanmarcke root over 3σ carried to the next pair's start (:func:`_separation`), and of an
# integral root over its Vanmarcke start carried to the next search's (:func:`_separation_integral`).
# The rules differ alike along a row (El Centro: integral roots 5-12 % above Vanmarcke's on every
# pair and peak); over the cost table's scenes at p = 0.1 and 0.5, 187 integral evaluations
# against 207 without the ratio, and 20 Vanmarcke ones at p = 0.5 under each modulated envelope
# against 48 each (from 3σ, the whole range); roots within 1.6e-7.
START_SPAN = (0.3, 1.5)
START_CARRY = (0.8, 1.25)

# the states of :func:`_search`'s loop: what the evaluation it has just made was for
_FIRST, _NEWTON, _SECANT, _LOW, _HIGH, _ILLINOIS = range(6)


def _search(excess, hi, guess=None, slope=None):
    """The root of ``excess`` (falling in the level; any shape, the columns stepping together)
    from a start ``guess`` (a hazard rule's root, or 3σ) and a ``slope`` d(excess)/d(level²)
    there (that rule's, or the Gaussian tail's −1/2σ²), on x = level² where the
    excess is nearly linear: a Newton step with that slope, then secant steps through the last
    two evaluations until the last two settle it (``SECANT_SETTLED``: two evaluations where the
    start and slope are good, four where the slope is 2× off); where ``SECANT_STEPS`` evaluations
    leave it more than ``SECANT_TRUST`` off or unsettled (``SECANT_LAST``), or a step lands
    outside (0, hi²] or has no slope, ``ROOT_ITERATIONS`` Illinois
    iterations over the whole range [1e-5·hi, hi] (:func:`_root`) instead, as with no ``guess``.
    One loop that evaluates ``excess`` once per pass: the program holds one copy of it, not one
    per step."""
    x_lo, x_hi = (1e-5 * hi) ** 2, hi**2

    def body(state):
        stage, count, x, xa, ea, lo, f_lo, up, f_up, side, _ = state
        e = excess(jnp.sqrt(x))
        # what follows each stage: (next stage, next x, and the points and bracket kept)
        newton = jnp.clip(x - e / jnp.minimum(slope, -1e-300), 0.25 * x, 4.0 * x)
        newton = jnp.where(jnp.isfinite(newton), newton, 1.1 * x)  # a hazard slope of no use: a step of 10 %
        secant = _secant(xa, ea, x, e)

        def first():
            return _NEWTON, count, newton, x, e, lo, f_lo, up, f_up, side, False

        def after_step():  # a Newton or secant step's evaluation: the secant through the last two
            steps = count + 1
            go_on = jnp.all(jnp.isfinite(secant) & (secant > 0) & (secant < x_hi))
            settled = jnp.all((jnp.abs(ea * e) < SECANT_SETTLED) & (jnp.abs(e) < SECANT_TRUST))
            last = steps >= SECANT_STEPS - 1
            close = jnp.all((jnp.abs(e) < SECANT_TRUST) & (jnp.abs(ea * e) < SECANT_LAST * SECANT_SETTLED))
            done = go_on & (settled | (last & close))
            stage = jnp.where(done, _ILLINOIS, jnp.where(go_on & ~last, _SECANT, _LOW))
            return stage, jnp.where(stage == _LOW, 0, steps), jnp.where(done | (stage == _SECANT), secant, x_lo), x, e, lo, f_lo, up, f_up, side, done

        def low():
            return _HIGH, count, x_hi, xa, ea, x, e, up, f_up, side, False

        def high():
            falsi = jnp.clip((lo * e - x * f_lo) / (e - f_lo), lo, x)
            return _ILLINOIS, count, falsi, xa, ea, lo, f_lo, x, e, side, False

        def illinois():  # regula falsi, halving the excess kept at an end twice running
            below = e > 0  # the root lies above x
            f_up2 = jnp.where(below & (side > 0), 0.5 * f_up, f_up)
            f_lo2 = jnp.where(~below & (side < 0), 0.5 * f_lo, f_lo)
            lo2, f_lo2 = jnp.where(below, x, lo), jnp.where(below, e, f_lo2)
            up2, f_up2 = jnp.where(below, up, x), jnp.where(below, f_up2, e)
            falsi = jnp.clip((lo2 * f_up2 - up2 * f_lo2) / (f_up2 - f_lo2), lo2, up2)
            last = count + 1 >= ROOT_ITERATIONS
            best = jnp.where(jnp.abs(f_lo2) < jnp.abs(f_up2), lo2, up2)
            return (_ILLINOIS, count + 1, jnp.where(last, best, falsi), xa, ea, lo2, f_lo2, up2, f_up2,
                    jnp.where(below, 1, -1), last)

        out = jax.lax.switch(stage, [first, after_step, after_step, low, high, illinois])
        return tuple(jnp.asarray(v, dtype=jnp.asarray(w).dtype) for v, w in zip(out, state))

    zero = jnp.zeros_like(hi)
    if guess is None:
        stage, x, slope = _LOW, x_lo, zero
    else:
        stage, x = _FIRST, guess**2
    start = (jnp.asarray(stage), jnp.asarray(0), x, zero, zero, x_lo, zero, x_hi, zero, jnp.zeros(hi.shape, int), jnp.asarray(False))
    state = jax.lax.while_loop(lambda state: ~state[-1], body, start)
    return jnp.sqrt(state[2])


# Illinois iterations of the level searches over the whole range (each: one evaluation of the
# hazard's integral, or of the integral equation where :func:`_search`'s steps give up).
ROOT_ITERATIONS = 12
# How far from log(target) the excess at a required gap may be for its derivatives (``separation(...,
# wrt=...)``, the implicit function theorem) to be taken: the searches settle to far less
# (measured at most 1.2e-6: the reference, Kanai-Tajimi and El Centro at 20 s, both rules,
# p = 0.1 and 0.5), so a larger one is a search that did not converge.
ROOT_EXCESS = 1e-4


def _log_excess(level, var, vvar, dv, m1, ts, rule, target):
    """log ∫h dt − log target (per column): positive below the level sought."""
    return jnp.log(jnp.maximum(_survival_log(level, var, vvar, dv, m1, ts, rule), 1e-300)) - jnp.log(target)


def _square_slope(excess, level):
    """d(excess)/d(level²) at ``level`` (per column: the columns are independent), by one
    forward-mode derivative."""
    return jax.jvp(excess, (level,), (jnp.ones_like(level),))[1] / (2.0 * level)


@functools.partial(jax.jit, static_argnames=("t1", "rule", "start_of", "panels"))
def _separation(scene, t1, target, rule, start_of=None, panels=None):
    """Required gaps (each pair's own: its gap sets the level and the wave's delay across it, the
    other gaps held) and each oscillator's peak, by the Illinois method. With ``start_of`` (the
    rule whose searches start from these roots: "integral") on that rule's quadrature, by a
    Newton step from 3σ (a pair's: times the last pair's ratio of root to 3σ, START_SPAN) and
    secants (:func:`_search`; roots within about 1e-6 of Illinois'), and with the slopes
    d(excess)/d(level²) at the roots (else None). ``panels``: :func:`_panels` (None: every panel)."""
    quadrature = _quadrature(start_of or rule, panels)
    n = scene.n
    ts_np = _times(t1)
    ts = jnp.asarray(ts_np)
    base = jnp.concatenate([jnp.zeros(1), jnp.cumsum(scene.gap)]) / scene.wave_speed
    motion = relative_motion(scene, ts_np, quadrature=quadrature)
    scale = jnp.sqrt(jnp.max(motion.displacement_variance, 0))
    peak_excess = lambda b: _log_excess(b[None, :], motion.displacement_variance, motion.velocity_variance,
                                        motion.displacement_velocity, motion.moment1, ts, rule, target)
    # The hazard rule's own roots: Illinois over the whole range (14 evaluations). As the integral
    # rule's starts they need less: a Newton step from 3σ (the peaks'; a pair's 3σ times the
    # last pair's root over 3σ) with the Gaussian tail's slope −1/2σ² of the excess in level²,
    # then secants (:func:`_search`): 3-4 evaluations on most pairs and peaks, 4 failed steps and
    # the 14 of the whole range where the root is far from the start.
    def root(excess, hi, sd, ratio=1.0):
        return _search(excess, hi, 3.0 * ratio * sd, -0.5 / sd**2) if start_of else _root(excess, hi)

    peak = root(peak_excess, 40.0 * scale, scale)
    stationary = isinstance(scene.envelope, Stationary)
    if stationary:  # the delay is a phase on the node amplitudes: computed once, at zero delay
        w, weights, disp, vel = amplitudes(scene, ts_np, jnp.zeros(n), quadrature)
        disp, vel = jnp.moveaxis(disp, -1, 0), jnp.moveaxis(vel, -1, 0)  # (n, T, W): a pair's columns contiguous
    else:  # the delay is a shift in time of the undelayed states (and a phase): stepped once
        w, weights, states, system = undelayed_states(scene, ts_np, quadrature)

        def split(y):
            return _displacement_velocity(y, w)

    def pair(r, ratio):
        if stationary:
            # With τ = e^{−iωΔ/c} on oscillator r + 1's amplitudes (|τ| = 1), each moment of
            # δᵣ = uᵣ − uᵣ₊₁τ is a part that does not depend on Δ and a cross part linear in τ̄:
            # E[δ²] = Σ w(|Yᵣ|² + |Yᵣ₊₁|²) − 2 Re Σ w YᵣȲᵣ₊₁τ̄, and alike for E[δ̇²], λ₁ and E[δδ̇]
            # (whose cross part is Re Σ w(YᵣV̄ᵣ₊₁ + Ȳᵣ₊₁Vᵣ)τ̄). Built once per pair, so that each
            # trial gap of the search costs two real matrix-vector products.
            d0, d1, v0, v1 = disp[r], disp[r + 1], vel[r], vel[r + 1]
            p0, p1 = jnp.abs(d0) ** 2 + jnp.abs(d1) ** 2, jnp.abs(v0) ** 2 + jnp.abs(v1) ** 2
            own = jnp.stack([jnp.sum(weights * p0, 1), jnp.sum(weights * p1, 1),
                             jnp.sum(weights * jnp.real(d0 * jnp.conj(v0) + d1 * jnp.conj(v1)), 1), jnp.sum(weights * w * p0, 1)])
            cross = jnp.stack([2 * d0 * jnp.conj(d1), 2 * v0 * jnp.conj(v1), d0 * jnp.conj(v1) + jnp.conj(d1) * v0,
                               2 * w * d0 * jnp.conj(d1)]) * weights  # (4, T, W)
            # Re(Xτ̄) = Re X cos − Im X sin: two real products (a complex one is slower on the CPU)
            cross_re, cross_im = jnp.real(cross), jnp.imag(cross)
        else:
            d0, v0 = split(delayed_state(scene, states, system, r, base[r]))

        # ∫h dt of δᵣ over the level Δ, the delay across the pair Δ/c
        def excess(gap):
            gap = gap[0]
            if stationary:
                phase = w * gap / scene.wave_speed  # τ̄ = e^{iφ}
                var, vvar, dv, m1 = (own - cross_re @ jnp.cos(phase) + cross_im @ jnp.sin(phase))[:, :, None]
            else:
                d1, v1 = split(delayed_state(scene, states, system, r + 1, base[r] + gap / scene.wave_speed))
                var, vvar, dv, m1 = _pair_moments(d0 - d1, v0 - v1, w, weights)
            return _log_excess(jnp.reshape(gap, (1, 1)), var, vvar, dv, m1, ts, rule, target)

        hi = 40.0 * jnp.sqrt(jnp.max(motion.displacement_variance[:, r] + motion.displacement_variance[:, r + 1]))
        sd = jnp.sqrt(jnp.max(motion.relative_variance[:, r]))  # at the scene's own gap: a start
        found = root(excess, jnp.reshape(hi, (1,)), jnp.reshape(sd, (1,)), ratio)
        return found[0], (_square_slope(excess, found)[0] if start_of else None), found[0] / sd

    def chained(ratio, r):  # each pair's start: 3σ times the last root's ratio to its 3σ (START_SPAN)
        required, slope, found = pair(r, ratio)
        return jnp.clip(found / 3.0, *START_SPAN), (required, slope)

    # one traced pair for all: a compile that does not grow with n; the first from the peaks' ratio
    _, (required, slope) = jax.lax.scan(chained, jnp.clip(jnp.mean(peak / scale) / 3.0, *START_SPAN), jnp.arange(n - 1))
    return required, peak, motion.correlation[-1], slope, (_square_slope(peak_excess, peak) if start_of else None)


def _displacement_velocity(y, w):
    """Node amplitudes (T, W) of displacement and velocity of the states ``y`` (T, W, 2) of
    :func:`delayed_state` (the velocity with the e^{iωt} of its node's rotation)."""
    return y[..., 0], y[..., 1] + 1j * w * y[..., 0]


def _pair_moments(rd, rv, w, weights):
    """E[δ²], E[δ̇²], E[δδ̇] and λ₁ (T, 1) of a relative motion of node amplitudes ``rd``, ``rv``
    (T, W): what a hazard rule's excess takes (:func:`_log_excess`)."""
    var = jnp.sum(weights * jnp.abs(rd) ** 2, 1)[:, None]
    vvar = jnp.sum(weights * jnp.abs(rv) ** 2, 1)[:, None]
    dv = jnp.sum(weights * jnp.real(rd * jnp.conj(rv)), 1)[:, None]
    m1 = jnp.sum(weights * w * jnp.abs(rd) ** 2, 1)[:, None]
    return var, vvar, dv, m1


def _excess_of(probability, target):
    """The root function of the integral rule's searches, log(−log(1 − P)) − log target (shape
    (1,)), of the probability P by t1."""
    p = jnp.clip(probability, 1e-300, 1.0 - 1e-16)
    return jnp.reshape(jnp.log(-jnp.log1p(-p)) - jnp.log(target), (1,))


def _fixed_motion_excess(z, zv, dt, target, weights, qualified=True):
    """level (shape (1,)) ↦ :func:`_excess_of` for one motion (:func:`_probability_of`: a
    building's own peak search, where only the level moves)."""
    probability = _probability_of(z, zv, dt, weights, qualified)
    return lambda level: _excess_of(probability(level[0])[-1], target)


def _integral_excess(level, z, zv, dt, target, weights, qualified=True):
    """:func:`_fixed_motion_excess` at one level (a pair's trial gap, which moves the motion)."""
    return _fixed_motion_excess(z, zv, dt, target, weights, qualified)(level)


@functools.partial(jax.jit, static_argnames=("t1", "panels", "rule"))
def _separation_integral(scene, t1, target, start, start_peak, slope, slope_peak, panels=None, rule="integral"):
    """Required gaps and peaks by the integral ``rule`` ("integral" or "madsen_krenk"), each
    search started near the hazard rule's root (``start``, ``start_peak``); a trial gap moves the
    level and the wave's delay across the pair, so each builds its pair's two-time covariances again."""
    qualified = rule == "integral"
    ts_np = _grid(t1, "integral")
    dt = float(ts_np[1] - ts_np[0])
    base = jnp.concatenate([jnp.zeros(1), jnp.cumsum(scene.gap)]) / scene.wave_speed
    w, weights, states, system = undelayed_states(scene, ts_np, _quadrature("integral", panels))
    phase = _phase(ts_np, w)

    def column(c, delay):  # oscillator c's amplitudes (T, W) at the wave's delay, phased
        d, v = _displacement_velocity(delayed_state(scene, states, system, c, delay), w)
        return d * phase, v * phase

    sigma = jnp.sqrt(jnp.max(jnp.sum(weights[:, None] * jnp.abs(states[..., 0]) ** 2, 1), 0))  # (n,), largest over t

    def search(excess, scale, guess, slope):  # the whole range, where the steps from the guess fail: up to 40 scales
        return _search(excess, jnp.reshape(40.0 * scale, (1,)), jnp.reshape(guess, (1,)), slope)[0]

    def peak(c, ratio):  # a building's own motion: only the level moves
        z, zv = column(c, base[c])
        return search(_fixed_motion_excess(z, zv, dt, target, weights, qualified), sigma[c], ratio * start_peak[c], slope_peak[c])

    def pair(r, ratio):
        z0, v0 = column(r, base[r])

        def excess(gap):
            z1, v1 = column(r + 1, base[r] + gap[0] / scene.wave_speed)
            return _integral_excess(gap, z0 - z1, v0 - v1, dt, target, weights, qualified)

        return search(excess, sigma[r] + sigma[r + 1], ratio * start[r], slope[r])  # σ_δ ≤ σᵣ + σᵣ₊₁

    def chained(find, starts, ratio):
        # each search starts at its hazard-rule root times the ratio of the last search's root to
        # its own start (clipped to START_CARRY): the two rules' roots differ alike along a row
        def one(ratio, k):
            found = find(k, ratio)
            return jnp.clip(found / starts[k], *START_CARRY), found

        return jax.lax.scan(one, ratio, jnp.arange(starts.shape[0]))

    ratio, required = chained(pair, start, jnp.ones(()))
    _, peaks = chained(peak, start_peak, ratio)
    return required, peaks


def separation(scene: Scene, t1: float, probability: float = 0.1, *, rule: str = "integral",
               wrt: tuple[str, ...] | list[str] | str | None = None) -> Separation:
    """Per pair, the gap at which the probability of at least one contact by ``t1`` equals
    ``probability`` (its own gap varied, which moves the level and the wave's delay across it),
    and beside it ABS, SRSS and the double-difference rule from the peak displacements of the
    same probability (:class:`Separation`), all by the first-passage ``rule`` of
    :func:`pounding_probability`. The integral rule's searches start from the Vanmarcke rule's
    roots and slopes, each root times the previous search's ratio of integral root to Vanmarcke
    root (a Newton step, then secant steps: two or three evaluations of the integral equation
    each, :func:`_search`).

    ``wrt``: scene fields of :data:`SEPARATION_PARAMETERS` (``"stiffness"``, ``"mass"``, …); then
    ``Separation.derivatives[field]`` holds d(required gap of pair r)/d(field) for every pair
    (rows) and every entry of the field (columns), by the implicit function theorem at each
    root: −(∂e/∂field)/(∂e/∂gap) of the excess e the search solved, both from one reverse-mode
    pass a pair (every quadrature panel; ``docs/model.md`` § 13.4). A pair's own gap is its
    unknown, so ``derivatives["gap"][r, r]`` is 0; the other gaps move the wave's delays. Where
    two buildings of the row are the same (the presets repeat buildings 1 and 2) the quadrature
    has a kink in their mass, stiffness and loss factor, and those derivatives are one-sided."""
    names = _derivative_names(wrt)
    return _required_gaps(scene, t1, probability, rule, wrt=names)


def _derivative_names(wrt) -> tuple[str, ...]:
    if wrt is None:
        return ()
    names = (wrt,) if isinstance(wrt, str) else wrt
    if not isinstance(names, (tuple, list)) or not names:
        raise ValueError(f"wrt: expected a field name or a list of them, got {wrt!r}")
    for name in names:
        if name not in SEPARATION_PARAMETERS:
            raise ValueError(f"wrt: {name!r} is not a field the pounding statistics can be differentiated in; expected one of "
                             f"{', '.join(SEPARATION_PARAMETERS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"wrt: a field named twice in {list(names)!r}")
    return tuple(names)


def _required_gaps(scene: Scene, t1: float, probability: float, rule: str, at_least: int = 0,
                   wrt: tuple[str, ...] = ()) -> Separation:
    """:func:`separation` on at least ``at_least`` panels (:func:`_panels`)."""
    _check(scene, t1, rule)
    if isinstance(probability, bool) or not isinstance(probability, (int, float, np.floating)) or not 0 < probability < 1:
        raise ValueError(f"probability: must be in (0, 1), got {probability!r}")
    target = -np.log1p(-float(probability))
    hazard_rule = rule if rule in HAZARD_RULES else "vanmarcke"
    start_of = None if rule in HAZARD_RULES else rule
    bare = _bare(scene)
    panels = _panels(bare, rule, at_least)
    required, peak, rho, slope, slope_peak = served("pounding.separation", _separation, {"scene": bare, "target": target},
                                                     {"t1": float(t1), "rule": hazard_rule, "start_of": start_of, "panels": panels})
    if rule not in HAZARD_RULES:
        found = {"scene": bare, "target": target, "start": required, "start_peak": peak, "slope": slope, "slope_peak": slope_peak}
        required, peak = served("pounding.separation_integral", _separation_integral, found,
                                {"t1": float(t1), "panels": panels, "rule": rule})
    required, peak, rho = (np.asarray(x) for x in (required, peak, rho))
    derivatives = None
    if wrt:
        values = {name: jnp.asarray(getattr(bare, name), float) for name in wrt}
        if not np.all(np.isfinite(required)):
            raise FloatingPointError(f"separation: no required gap found on every pair ({required.tolist()!r}), "
                                     f"so there is nothing to differentiate")
        at_root, (d_field, d_gap) = _gap_gradients(bare, float(t1), values, jnp.asarray(required), rule)
        # the implicit function theorem holds at a root: the excess there is log(target) (up to the search's settling)
        off = np.abs(np.asarray(at_root) - np.log(target))
        d_gap = np.asarray(d_gap)
        if not np.all(off <= ROOT_EXCESS):
            raise FloatingPointError(f"separation: the excess at the required gap of pair {int(np.argmax(off)) + 1} is "
                                     f"{float(np.max(off)):.3g} off its root, so its derivatives would be wrong")
        if not np.all(np.isfinite(d_gap)) or np.any(d_gap >= 0):
            raise FloatingPointError(f"separation: the probability does not fall with the gap at the required gaps "
                                     f"(d(excess)/d(gap) = {d_gap.tolist()!r}), so the derivatives are undefined there")
        derivatives = _finite_derivatives("separation", {
            name: -np.asarray(d_field[name]) / d_gap.reshape((-1,) + (1,) * (np.ndim(d_field[name]) - 1)) for name in wrt})
    u1, u2 = peak[:-1], peak[1:]
    return Separation(
        scene, float(t1), float(probability), rule, required, peak, rho, u1 + u2, np.sqrt(u1**2 + u2**2),
        np.sqrt(np.maximum(u1**2 + u2**2 - 2 * rho * u1 * u2, 0.0)), derivatives,
    )


@functools.partial(jax.jit, static_argnames=("t1", "rule"))
def _gap_gradients(scene, t1, values, required, rule):
    """Per pair r, at its gap ``required[r]``: the excess eᵣ = log(−log(1 − Pᵣ)) ((n−1,); the searches'
    less log(target)), and ∂eᵣ/∂field for the fields of ``values`` ((n−1, field's shape) each) and
    ∂eᵣ/∂gapᵣ ((n−1,)), of the very excess that the searches of :func:`_separation` (hazard rules) and
    :func:`_separation_integral` (integral rule) solve: the same moments, the delay across the
    pair Δᵣ/c on oscillator r + 1's amplitudes (a phase under the stationary envelope, a shift
    in time of the undelayed states under any other). One reverse-mode pass a pair, every
    panel (a derivative in the oscillators' values moves the panels' edges)."""
    n = scene.n
    integral = rule not in HAZARD_RULES
    ts_np = _grid(t1, "integral") if integral else _times(t1)
    quadrature = _quadrature(rule)
    stationary = isinstance(scene.envelope, Stationary)

    def excess(fields, r, g):
        moved = _with_fields(scene, fields)
        if stationary and not integral:
            w, weights, disp, vel = amplitudes(moved, ts_np, jnp.zeros(n), quadrature)
            turn = jnp.exp(-1j * w * g / moved.wave_speed)  # the delay across the pair: τ on oscillator r + 1
            rd = jnp.take(disp, r, axis=-1) - jnp.take(disp, r + 1, axis=-1) * turn
            rv = jnp.take(vel, r, axis=-1) - jnp.take(vel, r + 1, axis=-1) * turn
        else:
            w, weights, states, system = undelayed_states(moved, ts_np, quadrature)
            base = jnp.concatenate([jnp.zeros(1), jnp.cumsum(moved.gap)]) / moved.wave_speed
            d0, v0 = _displacement_velocity(delayed_state(moved, states, system, r, base[r]), w)
            d1, v1 = _displacement_velocity(delayed_state(moved, states, system, r + 1, base[r] + g / moved.wave_speed), w)
            rd, rv = d0 - d1, v0 - v1
        if integral:
            phase = _phase(ts_np, w)
            return _integral_excess(jnp.reshape(g, (1,)), rd * phase, rv * phase, float(ts_np[1] - ts_np[0]), 1.0, weights,
                                    rule == "integral")[0]
        return _log_excess(jnp.reshape(g, (1, 1)), *_pair_moments(rd, rv, w, weights), jnp.asarray(ts_np), rule, 1.0)[0]

    grad = jax.value_and_grad(excess, argnums=(0, 2))
    return jax.lax.map(lambda r: grad(values, r, required[r]), jnp.arange(n - 1))


@functools.partial(jax.jit, static_argnames=("t1", "rule", "panels"))
def _against_gap(scene, t1, gaps, rule, panels=None):
    ts = _grid(t1, rule)

    def one(r, g):
        moved = eqx.tree_at(lambda s: s.gap, scene, scene.gap.at[r].set(g))
        if rule in HAZARD_RULES:
            return _probability(moved, t1, rule, panels)[0][-1, r]
        disp, vel, weights = _weighted(moved, ts, panels)
        z, zv = disp[:, :, r] - disp[:, :, r + 1], vel[:, :, r] - vel[:, :, r + 1]
        return _integral_probability(g, z, zv, float(ts[1] - ts[0]), weights, rule == "integral")[-1]

    if rule in HAZARD_RULES:
        return jnp.stack([jax.vmap(lambda g: one(r, g))(gaps) for r in range(scene.n - 1)], -1)
    # the integral rule's two-time covariances, one gap at a time
    return jnp.stack([jax.lax.map(lambda g: one(r, g), gaps) for r in range(scene.n - 1)], -1)


def probability_against_gap(scene: Scene, t1: float, gaps, *, rule: str = "integral") -> np.ndarray:
    """P(at least one contact by ``t1``) of each pair (columns) at each of ``gaps`` (rows, m),
    that pair's gap set to the value and the others held (one compiled program: the gaps vmapped
    under a hazard rule, mapped one by one under the integral rule, whose two-time arrays are the
    memory)."""
    _check(scene, t1, rule)
    gaps = np.asarray(gaps, dtype=float)
    if gaps.ndim != 1 or gaps.size == 0 or not np.all(np.isfinite(gaps)) or np.any(gaps <= 0):
        raise ValueError(f"gaps: expected positive finite gaps, got {gaps.tolist()!r}")
    return np.asarray(_against_gap(scene, float(t1), jnp.asarray(gaps), rule, _panels(_bare(scene), rule)))


def gap_tradeoff(scene: Scene, t1: float, gaps, *, model: str = "moments", rule: str = "integral", progress: bool | None = None):
    """What a smaller gap costs: for every gap of ``gaps`` (m; all pairs at that gap) the
    collision work per pair by ``t1`` (``model``, through :func:`powerbalance.sweep`, whatever
    the scene's spectrum, envelope or record) and the pounding
    probability per pair, as an ``xarray.Dataset`` (dims ``gap``, ``pair``): the picture behind
    choosing between separating and filling the gap (:func:`powerbalance.plot_gap_tradeoff`)."""
    import xarray as xr

    _check(scene, t1, rule)
    gaps = np.asarray(gaps, dtype=float)
    if gaps.ndim != 1 or gaps.size == 0 or not np.all(np.isfinite(gaps)) or np.any(gaps <= 0):
        raise ValueError(f"gaps: expected positive finite gaps, got {gaps.tolist()!r}")
    from ._sweep import sweep

    ds = sweep(scene, t1, model=model, gap=gaps, progress=progress)
    work = np.asarray(ds["collision_work"].values)
    probability = np.stack([pounding_probability(scene.replace(gap=float(g)), t1, rule=rule).final for g in gaps])
    pairs = [f"{r + 1}-{r + 2}" for r in range(scene.n - 1)]
    return xr.Dataset(
        {"collision_work": (("gap", "pair"), work, {"units": "J", "long_name": f"collision work by t1 ({model} model)"}),
         "probability": (("gap", "pair"), probability, {"long_name": f"P(at least one contact by t1) ({rule})"})},
        coords={"gap": ("gap", gaps, {"units": "m"}), "pair": pairs},
        attrs={"scene": scene.name, "t1_s": float(t1), "model": model, "rule": rule},
    )
