"""The second-moment model against closed forms of impacts under random input.

One oscillator (m = 1, f = 1 Hz, ζ = 0.05) beside a wall: a neighbour of 10⁴ times its mass at
400 Hz, no wave delay, under white noise over 0–60 Hz (G = 0.1, D = G/2). Stationary states from
``pb.steady_state`` (one compiled program for all). The limits, their derivations and the Monte
Carlo checks behind them: ``docs/model.md`` § 11.9. Where the model misses a limit, the test is
``xfail(strict=True)`` with the measured value.
"""

from __future__ import annotations

import functools
import math

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.optimize
import scipy.stats

import powerbalance as pb
from powerbalance._models._moments import MomentState, stationary_covariance
from powerbalance._relations._contact import contact_damping, contact_damping_ratio, kelvin_voigt_restitution
from powerbalance._scene import anonymous

# the wall is far outside the paper model's ranges (mass ratio, frequency ratio): its warnings are not the point here
# slow: the stationary solve's own program for n = 2 (the default suite measured 5:36 with it, quiet)
pytestmark = [pytest.mark.filterwarnings("ignore::powerbalance.ValidityWarning"), pytest.mark.slow]

OMEGA, ZETA, G = 2 * np.pi, 0.05, 0.1
D = G / 2  # the white input's intensity per unit mass (E[w(t)w(t + τ)] = Dδ(τ))
ZERO_GAP = 1e-8  # a gap must be > 0; 3e-7 of the displacement's standard deviation


def _wall(gap: float, contact_loss_factor: float = 0.0, contact_stiffness: float = 1e5) -> pb.Scene:
    return pb.Scene(
        mass=[1.0, 1e4], stiffness=[OMEGA**2, 1e4 * (2 * np.pi * 400) ** 2], loss_factor=[2 * ZETA, 2 * ZETA],
        gap=[gap], contact_stiffness=[contact_stiffness], contact_loss_factor=[contact_loss_factor], psd=G,
        band=[0.0, 60.0], wave_speed=1e9, name="wall",
    )


@functools.lru_cache(maxsize=None)
def _steady(gap: float, contact_loss_factor: float = 0.0, contact_stiffness: float = 1e5, closure: str = "truncated"):
    import warnings

    scene = _wall(gap, contact_loss_factor, contact_stiffness)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        return scene, pb.steady_state(scene, model=pb.MomentModel(closure=closure))


def _free_variances(scene: pb.Scene) -> tuple[float, float]:
    """⟨u²⟩ and ⟨u̇²⟩ of the oscillator without contacts (the model's own C_lin)."""
    c = np.asarray(stationary_covariance(anonymous(scene), 1))
    return float(c[1, 0, 0, 0]), float(c[1, 0, 1, 1])


def _rate(scene: pb.Scene, steady: pb.SteadyState) -> float:
    model = pb.MomentModel().bind(scene)
    state = MomentState(steady.second_moment, steady.mean, jnp.zeros(1), jnp.zeros(2), jnp.zeros(2))
    return float(model.pair_statistics(state)["rate"][0])


@pytest.mark.parametrize("gap", [ZERO_GAP, 0.01, 0.03, 0.06])
def test_elastic_impacts_keep_the_gibbs_density(gap):
    """E2 and E3: elastic impacts (ε = 1) at a gap d leave the Gibbs density exp(−H/σ_v²) cut at
    the wall: x a Gaussian truncated at d, v independent with its free variance, so
    ν = (ω/2π) e^{−d²/2σ²}/Φ(d/σ) (ω/π at d = 0), E[u̇²] = σ_v², E[u²] = σ²(1 − αφ(α)/Φ(α)),
    α = d/σ, and no collision work. Measured: rates within 5e-4, variances within 2e-3."""
    scene, steady = _steady(gap)
    uu0, vv0 = _free_variances(scene)
    sigma = math.sqrt(uu0)
    a = gap / sigma
    rate = (OMEGA / (2 * np.pi)) * math.exp(-0.5 * a * a) / scipy.stats.norm.cdf(a)
    assert _rate(scene, steady) == pytest.approx(rate, rel=1e-3)
    m = np.asarray(steady.second_moment)[1, 0]
    mean = np.asarray(steady.mean)[0]
    truncated = uu0 * (1 - a * scipy.stats.norm.pdf(a) / scipy.stats.norm.cdf(a))  # E[x²] of the cut Gaussian
    assert m[0, 0] == pytest.approx(truncated, rel=3e-3)
    assert m[1, 1] == pytest.approx(vv0, rel=3e-3)
    assert abs(mean[1]) <= 1e-9 * math.sqrt(vv0)
    assert abs(float(steady.collision_power[0])) <= 1e-12 * float(steady.input_power[0])


def _loss_factor_for(restitution: float) -> float:
    """The contact loss factor whose free-impact restitution is ``restitution`` on the wall."""
    unit = float(contact_damping_ratio(_wall(ZERO_GAP, 1.0))[0])  # ζ of η_c = 1 (ζ ∝ η_c)
    zeta = scipy.optimize.brentq(lambda z: float(kelvin_voigt_restitution(jnp.asarray(z))) - restitution, 1e-9, 0.999)
    return zeta / unit


@pytest.mark.parametrize("restitution", [0.9, 0.7, 0.5])
def test_zero_gap_virial(restitution):
    """E4: at zero gap x = 0 at every impact, so d⟨xẋ⟩/dt = ⟨ẋ²⟩ − ω²⟨x²⟩ − 2ζω⟨xẋ⟩ with nothing
    from the impacts, and in the stationary state E[ẋ²] = ω²E[x²] for any restitution. The model
    holds it to 1 % (measured 0.9983, 0.9970, 0.9957 at ε = 0.9, 0.7, 0.5: the band's cut at 60 Hz
    and the wall's own motion)."""
    scene, steady = _steady(ZERO_GAP, _loss_factor_for(restitution))
    assert float(pb.MomentModel().bind(scene).restitution[0]) == pytest.approx(restitution, abs=1e-9)
    m = np.asarray(steady.second_moment)[1, 0]
    assert m[1, 1] / (OMEGA**2 * m[0, 0]) == pytest.approx(1.0, abs=1e-2)


def test_near_elastic_impacts_are_an_added_damping():
    """E5 (stochastic averaging of the energy envelope): impacts of ε = 0.9 at zero gap act as the
    damping α = (2ω/π)(1 − ε)/(1 + ε), E[H] = D/(4(ζω + α)), P_c/P_in = α/(ζω + α); a Monte Carlo
    agreed to 0.4 % and 1 %. The model: E[H] 1.022×, P_c/P_in 0.966× (measured), within 5 %."""
    scene, steady = _steady(ZERO_GAP, _loss_factor_for(0.9))
    alpha = (2 * OMEGA / np.pi) * (1 - 0.9) / (1 + 0.9)
    assert float(steady.energy[0]) == pytest.approx(D / (4 * (ZETA * OMEGA + alpha)), rel=5e-2)
    share = float(steady.collision_power[0]) / float(steady.input_power[0])
    assert share == pytest.approx(alpha / (ZETA * OMEGA + alpha), rel=5e-2)


def _gibbs_collision_power(scene: pb.Scene) -> float:
    """E6: with a Kelvin–Voigt contact of light damping the density is the Gibbs density of the
    total potential ½ω²x² + ½(k_c/m)(x − d)²·1[x > d], and the dashpot dissipates
    c_c σ_v² Pr[x > d]: P_c = (D/2)γ/(2ζω + γ), γ = c_c Pr[x > d]/m."""
    gap, kc = float(scene.gap[0]), float(scene.contact_stiffness[0])
    _, vv0 = _free_variances(scene)

    def weight(x):
        return math.exp(-(0.5 * OMEGA**2 * x * x + (0.5 * kc * (x - gap) ** 2 if x > gap else 0.0)) / vv0)

    inside = scipy.integrate.quad(weight, gap, 1.0, limit=200)[0]
    outside = scipy.integrate.quad(weight, -1.0, gap, limit=200)[0]
    gamma = float(contact_damping(scene)[0]) * inside / (inside + outside)
    return (D / 2) * gamma / (2 * ZETA * OMEGA + gamma)


@pytest.mark.parametrize("closure", ["truncated", "soft"])
def test_a_stiff_lightly_damped_contact_is_the_impulsive_limit(closure):
    """E6 in its rigid limit (k_c = 100k, η_c = 0.05, zero gap): the model's collision power is
    within 5 % of the Gibbs result (measured 1.027× with the cut Gaussian, 0.962× with the soft
    barrier, κ = 100)."""
    scene, steady = _steady(ZERO_GAP, 0.05, 100 * OMEGA**2, closure)
    assert float(steady.collision_power[0]) == pytest.approx(_gibbs_collision_power(scene), rel=5e-2)


@pytest.mark.xfail(strict=True, reason="impulsive impacts: at k_c = k the cut Gaussian gives 1.98x the Gibbs collision "
                                       "power at zero gap, 2.07x at a gap of 0.63 sigma; the soft barrier's density "
                                       "1.16x and 1.43x (measured)")
@pytest.mark.parametrize("closure", ["truncated", "soft"])
@pytest.mark.parametrize("gap", [ZERO_GAP, 0.02])
def test_a_soft_contact_dissipates_by_its_time_in_contact(gap, closure):
    """E6 for a soft contact (k_c = k, η_c = 0.05): the collision power is the dashpot's
    time-fraction in contact times the velocity variance; an impulsive model knows only a
    restitution, and is too high: twice with the cut Gaussian, less with the Gibbs density of the
    soft contact behind the rate (``closure="soft"``), whose impacts still lose the restitution's
    1 − ε² each."""
    scene, steady = _steady(gap, 0.05, OMEGA**2, closure)
    assert float(steady.collision_power[0]) == pytest.approx(_gibbs_collision_power(scene), rel=0.1)


def test_der_kiureghian_correlation_of_two_oscillators():
    """E7: under white noise without a wave delay the displacements of two oscillators (β = ω₂/ω₁)
    correlate by ρ = 8√(ζ₁ζ₂)(ζ₁ + βζ₂)β^{3/2}/[(1 − β²)² + 4ζ₁ζ₂β(1 + β²) + 4(ζ₁² + ζ₂²)β²];
    C_lin's correlation equals it to 1e-3 (the band's cut at 60 Hz)."""
    for beta, (z1, z2) in [(1.1, (0.05, 0.05)), (1.5, (0.02, 0.08)), (0.7, (0.05, 0.1))]:
        w2 = beta * OMEGA
        scene = pb.Scene(mass=[1.0, 1.0], stiffness=[OMEGA**2, w2**2], loss_factor=[2 * z1, 2 * z2], gap=[1.0],
                         contact_stiffness=[1e3], contact_loss_factor=[0.5], psd=G, band=[0.0, 60.0], wave_speed=1e9,
                         name="pair")
        c = np.asarray(stationary_covariance(anonymous(scene), 1))
        rho = c[2, 0, 0, 0] / math.sqrt(c[1, 0, 0, 0] * c[1, 1, 0, 0])
        num = 8 * math.sqrt(z1 * z2) * (z1 + beta * z2) * beta**1.5
        den = (1 - beta**2) ** 2 + 4 * z1 * z2 * beta * (1 + beta**2) + 4 * (z1**2 + z2**2) * beta**2
        assert rho == pytest.approx(num / den, abs=1e-3)
