"""A realisation of the base motion: stationary Gaussian acceleration with the scene's one-sided
spectrum G over its band, travelling along the row at the wave speed (paper eqs. 2 and 66).

Spectral representation with random phases (Shinozuka): on the band frequencies
fⱼ = (j + ½)Δf,

    a(t) = Σⱼ Aⱼ cos(2π fⱼ t + φⱼ),    Aⱼ = √(2 G wⱼ Δf),    φⱼ ~ U(0, 2π) independent,

wⱼ ∈ [0, 1] the part of the bin [jΔf, (j+1)Δf] inside [f_lo, f_hi]. Each component carries
the variance Aⱼ²/2 = G wⱼ Δf of its bin, so Var a = G (f_hi − f_lo) exactly, for every
realisation, and a is Gaussian in the limit of many components (hundreds here). The
frequencies start at Δf/2, never at 0, so the base velocity and displacement below are finite.

Travelling wave. Eq. (66), θ̂₀ᵣ = ωᵣΔᵣ/c, is the wave crossing the gap Δᵣ between neighbours:
the buildings have zero width and stand at x₀ = 0, xᵣ₊₁ = xᵣ + Δᵣ. Base r moves as
aᵣ(t) = a(t − xᵣ/c). The record is already stationary at every base at t = 0 (the sum above is
defined for all t, so t − xᵣ/c < 0 is fine): the energy model switches the excitation on at
t = 0 at every base at once, the oscillators at rest, and keeps the delay only as a phase lag.
A front that reaches base r at xᵣ/c would instead leave the far bases at rest for a while.

Base velocity and displacement are the analytic antiderivatives of the same sum, zero-mean and
stationary: vᵣ = Σⱼ Aⱼ/(2πfⱼ) sin(·), xᵣ = −Σⱼ Aⱼ/(2πfⱼ)² cos(·). With a flat acceleration
spectrum down to f_lo = 0 they are dominated by the lowest components and grow with the record
length: Var v = Σⱼ GΔf/(2πfⱼ)² = G/(8Δf) and Var x = G/(96Δf³) (reference, 30 s: L dt = 70.5 s,
σ_v ≈ 0.94 m/s, σ_x ≈ 19 m), and the difference between neighbouring bases, Var(xᵣ − xᵣ₊₁) ≈
Gτ²/(8Δf) with τ = Δ/c (σ ≈ 0.09 m, about the reference gap). Only the ``absolute`` contact of
:func:`powerbalance._direct.simulate_direct` and the OpenSees model use them; with f_lo = 0 their
collisions depend on the record length through Δf.

Evaluation. On the grid tₙ = n dt the sum is one FFT per base: with Δf = 1/(L dt),
a(tₙ) = Re[e^{iπn/L} Σⱼ cⱼ e^{2πijn/L}], cⱼ = Aⱼ e^{i(φⱼ − 2πfⱼτᵣ)} holding the delay τᵣ = xᵣ/c
exactly as a phase (no interpolation). L ≥ 2 (t₁ + τ_max)/dt, so the record, which repeats with
sign reversed after 1/Δf = L dt, does not repeat within the span any base sees.

Spectra, envelopes and records (``docs/model.md`` § 12). A spectrum shape S scales each bin's
variance, Aⱼ = √(2 G₀ S(fⱼ) wⱼ Δf). An envelope multiplies each base's record, aᵣ(tₙ) =
e(tₙ − τᵣ)·xᵣ(tₙ): the modulation travels with the wave. A recorded motion replaces the random
coefficients by the record's own, cⱼ = 2Δf·dt_rec·Σₖ aₖ e^{−2πifⱼk dt_rec} for fⱼ inside the band
(its band-limited interpolation onto the simulator's grid, exact at the record's samples for a
record band-limited below its Nyquist frequency), delayed at every base as above; the record is
zero after its end (L dt covers the record, the delays and t₁, so it does not wrap).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._excitation._envelopes import Stationary
from .._excitation._spectra import WhiteNoise
from .._scene import Scene

__all__ = [
    "GroundMotion",
    "base_positions",
    "arrival_delays",
    "record_length",
    "band_frequencies",
    "band_amplitudes",
    "record_coefficients",
    "realization_key",
    "sample_ground_motion",
    "sample_base_acceleration",
]


class GroundMotion(eqx.Module):
    """One realisation on the grid tₙ = n dt, n = 0 … steps: the base ``acceleration`` (m/s²),
    ``velocity`` (m/s) and ``displacement`` (m) of every oscillator, each (steps + 1, n)."""

    acceleration: Float[Array, "T n"]
    velocity: Float[Array, "T n"]
    displacement: Float[Array, "T n"]


def base_positions(gap: Float[Array, " n-1"]) -> Float[Array, " n"]:
    """xᵣ (m): x₀ = 0, xᵣ₊₁ = xᵣ + Δᵣ, buildings of zero width (eq. 66's travel across Δᵣ)."""
    return jnp.concatenate([jnp.zeros(1, dtype=gap.dtype), jnp.cumsum(gap)])


def arrival_delays(scene: Scene) -> Float[Array, " n"]:
    """τᵣ = xᵣ/c (s), the lag of base r behind base 0."""
    return base_positions(scene.gap) / scene.wave_speed


def record_length(steps: int, dt: float, max_delay: float, record_duration: float = 0.0) -> int:
    """FFT length L (a power of two): at least steps + 1 samples, and 1/Δf = L dt at least twice
    the span t₁ + τ_max that the bases see (and, for a recorded motion, at least the record's
    duration plus that span, so that its tail does not wrap into the start)."""
    span = steps * dt + max_delay
    need = max(steps + 1, math.ceil(2.0 * span / dt), math.ceil((span + record_duration) / dt) + 1)
    return 1 << (need - 1).bit_length()


def band_frequencies(length: int, dt: float | Float[Array, ""]) -> Float[Array, " J"]:
    """fⱼ = (j + ½)Δf (Hz), Δf = 1/(L dt), j = 0 … L/2 − 1 (up to the Nyquist frequency)."""
    df = 1.0 / (length * dt)
    return (jnp.arange(length // 2) + 0.5) * df


def band_amplitudes(
    psd: Float[Array, ""], band: Float[Array, " 2"], length: int, dt: float | Float[Array, ""], spectrum=None
) -> Float[Array, " J"]:
    """Aⱼ = √(2 G₀ S(fⱼ) wⱼ Δf) (m/s²), wⱼ the fraction of bin [jΔf, (j+1)Δf] inside the band,
    S the ``spectrum``'s shape at the bin's centre (1 for white noise)."""
    df = 1.0 / (length * dt)
    lower = jnp.arange(length // 2) * df
    inside = jnp.clip(jnp.minimum(band[1], lower + df) - jnp.maximum(band[0], lower), 0.0, None)
    if spectrum is not None and not isinstance(spectrum, WhiteNoise):
        inside = inside * spectrum.shape(lower + 0.5 * df)
    return jnp.sqrt(2.0 * psd * inside)


def record_coefficients(record, band, length: int, dt: float) -> np.ndarray:
    """cⱼ = 2Δf·dt_rec·Σₖ aₖ e^{−2πifⱼ k dt_rec} (m/s²) at fⱼ = (j + ½)Δf inside the band, 0
    outside (module docstring); host-side, once per ensemble."""
    df = 1.0 / (length * dt)
    f = (np.arange(length // 2) + 0.5) * df
    keep = np.flatnonzero((f >= float(band[0])) & (f <= float(band[1])))
    a = np.asarray(record.acceleration)
    k = np.arange(a.size) * record.time_step
    out = np.zeros(f.size, dtype=complex)
    for first in range(0, keep.size, 512):  # (512 × samples) at a time
        idx = keep[first : first + 512]
        out[idx] = np.exp(-2j * np.pi * f[idx, None] * k[None, :]) @ a
    return 2.0 * df * record.time_step * out


def realization_key(seed: int, index: int | Array) -> Array:
    """The key of realisation ``index`` of ensemble ``seed``: the same realisation whatever the
    batch it is drawn in."""
    return jax.random.fold_in(jax.random.key(seed), index)


def _series(coefficients: Array, length: int, steps: int) -> Float[Array, "T n"]:
    """Re Σⱼ cⱼ,ᵣ e^{2πi(j+½)n/L} for n = 0 … steps, one FFT per base (rows of ``coefficients``)."""
    n = jnp.arange(steps + 1)
    half_bin = jnp.exp(1j * jnp.pi * n / length)
    full = length * jnp.fft.ifft(coefficients, n=length, axis=-1)[:, : steps + 1]
    return jnp.real(full * half_bin).T


def sample_ground_motion(
    scene: Scene, dt: float | Float[Array, ""], steps: int, key: Array, length: int
) -> GroundMotion:
    """One realisation of the delayed base motion of every oscillator on tₙ = n dt.

    ``length`` is the FFT length of :func:`record_length` (static: it fixes the frequencies);
    ``key`` draws the phases (see :func:`realization_key`). Jittable and vmappable over keys.
    """
    f = band_frequencies(length, dt)
    c = _delayed_coefficients(scene, f, length, dt, key)
    omega = 2 * jnp.pi * f
    if not isinstance(scene.envelope, Stationary):
        raise ValueError("displacements: 'absolute' takes stationary motion only (the base displacement of a modulated record is not the modulated displacement)")
    return GroundMotion(
        acceleration=_series(c, length, steps),
        velocity=_series(c / (1j * omega), length, steps),
        displacement=_series(-c / omega**2, length, steps),
    )


def sample_base_acceleration(
    scene: Scene, dt: float | Float[Array, ""], steps: int, key: Array, length: int, record: Array | None = None
) -> Float[Array, "T n"]:
    """The acceleration of :func:`sample_ground_motion` alone (a third of the work), under the
    scene's envelope; ``record``: the coefficients of :func:`record_coefficients`, which replace
    the random ones (``key`` is then unused)."""
    f = band_frequencies(length, dt)
    a = _series(_delayed_coefficients(scene, f, length, dt, key, record), length, steps)
    if isinstance(scene.envelope, Stationary):
        return a
    t = jnp.arange(steps + 1) * dt
    delay = jax.lax.stop_gradient(arrival_delays(scene))
    return a * scene.envelope(t[:, None] - delay[None, :])


def _delayed_coefficients(scene, f, length, dt, key, record=None):
    """cⱼ,ᵣ = Aⱼ e^{iφⱼ} e^{−2πifⱼτᵣ} (or the record's cⱼ e^{−2πifⱼτᵣ}); the delay factor does not
    depend on the realisation, so under ``vmap`` over keys only e^{iφⱼ} is computed per
    realisation."""
    delay = jax.lax.stop_gradient(arrival_delays(scene))
    lag = jnp.exp(-2j * jnp.pi * f[None, :] * delay[:, None])
    if record is not None:
        return lag * record[None, :]
    amplitude = band_amplitudes(scene.psd, scene.band, length, dt, scene.spectrum)
    phase = 2 * jnp.pi * jax.random.uniform(key, f.shape, dtype=f.dtype)
    return lag * (amplitude * jnp.exp(1j * phase))[None, :]
