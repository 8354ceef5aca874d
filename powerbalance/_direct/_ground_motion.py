"""A realisation of the base motion: stationary Gaussian acceleration with the scene's one-sided
spectrum G over its band, travelling along the row at the wave speed (paper eqs. 2 and 66).

Spectral representation: on the frequencies fⱼ = jΔf of a real FFT of length L, Δf = 1/(L dt),

    a(t) = Re Σⱼ cⱼ e^{2πi fⱼ t},    E|cⱼ|² = Aⱼ²,    Aⱼ = √(2 G wⱼ Δf),

wⱼ the part of the bin [(j − ½)Δf, (j + ½)Δf] inside [f_lo, f_hi] (bin 1 also takes [0, ½Δf]:
there is no component at f = 0, so the base velocity and displacement below are finite, and
bin L/2, at the Nyquist frequency, is far above any band). Each component carries the mean
variance Aⱼ²/2 = G wⱼ Δf of its bin, so E[Var a] = G (f_hi − f_lo). The default draw
(``amplitudes="gaussian"``) takes each cⱼ complex Gaussian, independent (a Rayleigh amplitude
and a uniform phase): a Gaussian process at any number of components, the motion the
power-balance models assume. ``amplitudes="fixed"`` is Shinozuka's random-phase form,
cⱼ = Aⱼe^{iφⱼ}, φⱼ ~ U(0, 2π): Gaussian only in the limit of many components, and every
realisation carries exactly the same power over the FFT period, so time integrals (works,
failures) spread too little across realisations (``docs/model.md`` § 14.3).

Travelling wave. Eq. (66), θ̂₀ᵣ = ωᵣΔᵣ/c, is the wave crossing the gap Δᵣ between neighbours:
the buildings have zero width and stand at x₀ = 0, xᵣ₊₁ = xᵣ + Δᵣ. Base r moves as
aᵣ(t) = a(t − xᵣ/c). The record is already stationary at every base at t = 0 (the sum above is
defined for all t, so t − xᵣ/c < 0 is fine): the energy model switches the excitation on at
t = 0 at every base at once, the oscillators at rest, and keeps the delay only as a phase lag.

Base velocity and displacement are the analytic antiderivatives of the same sum, zero-mean and
stationary: vᵣ = Re Σⱼ cⱼ/(2πifⱼ) e^{2πifⱼt}, xᵣ = −Re Σⱼ cⱼ/(2πfⱼ)² e^{2πifⱼt}. With a flat acceleration
spectrum down to f_lo = 0 they are dominated by the lowest components and grow with the record
length (Var v ≈ G/(4π²Δf)·Σⱼ1/j², Var x ∝ G/Δf³), and so does the difference between
neighbouring bases. Only the ``absolute`` contact of :func:`powerbalance._direct.simulate_direct`
and the OpenSees model use them; with f_lo = 0 their collisions depend on the record length
through Δf.

Evaluation. On the grid tₙ = n dt the sum is one real inverse FFT per base and realisation
(SciPy's pocketfft, several threads): a(tₙ) = Re Σⱼ cⱼ e^{−2πifⱼτᵣ} e^{2πijn/L}, holding the
delay τᵣ = xᵣ/c exactly as a phase (no interpolation, no rounding to the grid).
L ≥ 2 (t₁ + τ_max)/dt: the record repeats after L dt, beyond the span any base sees, and Δf is
fine enough that a lightly damped resonance is covered by many components.

Realisation i of ensemble ``seed`` draws its coefficients from NumPy's generator seeded by the pair
(seed, i) (:func:`realization_rng`), whatever the batch it is drawn in.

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
    "realization_rng",
    "AMPLITUDES",
    "resolve_amplitudes",
    "sample_ground_motion",
    "sample_base_motion",
    "BaseMotion",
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
    """FFT length L (even, a product of small primes: SciPy's fast lengths): at least steps + 1 samples, 1/Δf = L dt at least twice the
    span t₁ + τ_max that the bases see (the record repeats after L dt; the factor two keeps Δf
    fine against the resonances), and, for a recorded motion, at least the record's duration plus
    that span, so that its tail does not wrap into the start."""
    from scipy.fft import next_fast_len

    span = steps * dt + max_delay
    need = max(steps + 1, math.ceil(2.0 * span / dt), math.ceil((span + record_duration) / dt) + 1)
    length = next_fast_len(need, real=True)
    while length % 2:  # even: the Nyquist bin is L/2
        length = next_fast_len(length + 1, real=True)
    return length


def band_frequencies(length: int, dt: float) -> np.ndarray:
    """fⱼ = jΔf (Hz), Δf = 1/(L dt), j = 0 … L/2 (the bins of a real FFT of length L)."""
    return np.arange(length // 2 + 1) / (length * float(dt))


def band_amplitudes(psd, band, length: int, dt: float, spectrum=None) -> np.ndarray:
    """Aⱼ = √(2 G₀ S(fⱼ) wⱼ Δf) (m/s²), wⱼ the part of bin [(j − ½)Δf, (j + ½)Δf] inside the band
    (bin 1 also covers [0, ½Δf]; bin 0, at f = 0, is empty), S the ``spectrum``'s shape at fⱼ (1
    for white noise)."""
    df = 1.0 / (length * float(dt))
    f = band_frequencies(length, dt)
    lower = np.maximum(f - 0.5 * df, 0.0)
    lower[1] = 0.0
    upper = f + 0.5 * df
    f_lo, f_hi = (float(x) for x in np.asarray(band))
    inside = np.clip(np.minimum(f_hi, upper) - np.maximum(f_lo, lower), 0.0, None)
    inside[0] = 0.0
    if spectrum is not None and not isinstance(spectrum, WhiteNoise):
        inside = inside * np.asarray(spectrum.shape(jnp.asarray(f)), dtype=float)
    return np.sqrt(2.0 * float(psd) * inside)


def record_coefficients(record, band, length: int, dt: float) -> np.ndarray:
    """cⱼ = 2Δf·dt_rec·Σₖ aₖ e^{−2πifⱼ k dt_rec} (m/s²) at fⱼ = jΔf inside the band, 0 outside
    (module docstring; the real inverse FFT weighs bins 0 and L/2 by half, as the record's own
    discrete Fourier series does); host-side, once per ensemble."""
    df = 1.0 / (length * dt)
    f = band_frequencies(length, dt)
    keep = np.flatnonzero((f >= float(band[0])) & (f <= float(band[1])))
    a = np.asarray(record.acceleration)
    k = np.arange(a.size) * record.time_step
    out = np.zeros(f.size, dtype=complex)
    for first in range(0, keep.size, 512):  # (512 × samples) at a time
        idx = keep[first : first + 512]
        out[idx] = np.exp(-2j * np.pi * f[idx, None] * k[None, :]) @ a
    return 2.0 * df * record.time_step * out


def realization_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of realisation ``index`` of ensemble ``seed``: the same realisation whatever
    the batch it is drawn in."""
    return np.random.default_rng([int(seed), int(index)])


def _series(coefficients: np.ndarray, length: int, workers: int = 1) -> np.ndarray:
    """Re Σⱼ cⱼ e^{2πijn/L} for n = 0 … L − 1 along the last axis (one real inverse FFT each)."""
    from scipy import fft

    return fft.irfft(coefficients, n=length, axis=-1, workers=workers, overwrite_x=True)


# the draws of random motion (``amplitudes``), "auto" first: Gaussian for random motion
AMPLITUDES = ("auto", "gaussian", "fixed")


def resolve_amplitudes(amplitudes, record: bool = False) -> str:
    """``amplitudes`` checked by name and "auto" resolved: "gaussian" for random motion, "fixed"
    for a record's own motion (which has no draw; "gaussian" is refused there)."""
    if not isinstance(amplitudes, str) or amplitudes not in AMPLITUDES:
        raise ValueError(f"amplitudes: expected one of {', '.join(map(repr, AMPLITUDES))}, got {amplitudes!r}")
    if record and amplitudes == "gaussian":
        raise ValueError(f"amplitudes: the recorded motion is the record's own (motion='record'); {amplitudes!r} is for random motion")
    if amplitudes == "auto":
        return "fixed" if record else "gaussian"
    return amplitudes


class BaseMotion:
    """The draws of one ensemble's base motion on tₙ = n dt, n = 0 … ``steps``, FFT length
    ``length``: everything that does not depend on the realisation (the band's bins, their
    amplitudes, the delay factors e^{−2πifⱼτᵣ}, the envelope at each base's delay) computed once;
    :meth:`draw` then costs, per realisation, its coefficients and one real inverse FFT per base.

    ``record``: the coefficients of :func:`record_coefficients`, which replace the random ones
    (one realisation). ``absolute``: also the offsets of neighbouring bases (stationary random
    motion only). ``delays``: the τᵣ of :func:`arrival_delays`, if known. ``amplitudes``:
    ``"gaussian"`` (default: a complex Gaussian coefficient of mean square Aⱼ², so a Rayleigh
    amplitude and a uniform phase) or ``"fixed"`` (each bin's amplitude Aⱼ, a uniform random
    phase): the same
    mean square, but only the Gaussian one is a Gaussian process at any number of bins; with fixed
    amplitudes the motion's power over the FFT period is the same in every realisation, so the
    spread of time integrals (work, failures) across realisations is too small (``docs/model.md``
    § 14.3)."""

    def __init__(self, scene: Scene, dt: float, steps: int, length: int, seed: int = 0, record=None,
                 absolute: bool = False, delays=None, amplitudes: str = "auto"):
        self.amplitudes = resolve_amplitudes(amplitudes, record is not None)
        if absolute and (record is not None or not isinstance(scene.envelope, Stationary)):
            raise ValueError("displacements: 'absolute' takes stationary random motion only")
        self.n, self.steps, self.length, self.seed, self.absolute = scene.n, steps, length, seed, absolute
        f = band_frequencies(length, dt)
        self.bins = f.size
        delay = np.asarray(arrival_delays(scene) if delays is None else delays, dtype=float)
        if record is not None:
            values = np.asarray(record)
        else:
            values = band_amplitudes(scene.psd, scene.band, length, dt, scene.spectrum)
        keep = np.flatnonzero(values != 0)
        # the band's bins are one run j₀ … j₁ (a slice, not a gather)
        first, last = (int(keep[0]), int(keep[-1]) + 1) if keep.size else (0, 0)
        self.window = slice(first, last)
        # cⱼ,ᵣ·L/2: the factor L/2 turns the inverse real FFT into the sum Re Σⱼ cⱼ e^{2πijn/L}
        self.lag = (0.5 * length) * np.exp(-2j * np.pi * f[self.window][None, :] * delay[:, None])
        self.record = None if record is None else self.lag * values[self.window]
        self.weight = values[self.window]
        self.omega = 2 * np.pi * f[self.window]
        self.omega[self.omega == 0] = 1.0  # bin 0 is empty
        self.envelope = _envelope(scene, dt, steps, delay)

    def coefficients(self, indices) -> np.ndarray:
        """cⱼ,ᵣ·L/2 (B, n, L/2 + 1) of the realisations ``indices`` (zero outside the band)."""
        out = np.zeros((len(indices), self.n, self.bins), dtype=complex)
        window = self.window
        if self.record is not None:
            out[:, :, window] = self.record
            return out
        for b, i in enumerate(indices):
            rng = realization_rng(self.seed, i)
            if self.amplitudes == "gaussian":
                g = rng.standard_normal((2, window.stop - window.start))
                np.multiply(self.lag, self.weight * ((g[0] + 1j * g[1]) / np.sqrt(2.0)), out=out[b][:, window])
            else:
                phase = rng.uniform(0.0, 2.0 * np.pi, window.stop - window.start)
                np.multiply(self.lag, self.weight * np.exp(1j * phase), out=out[b][:, window])
        return out

    def antiderivatives(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The coefficients of the displacement, −cⱼ/ωⱼ², and of the velocity, cⱼ/(iωⱼ), whose
        acceleration has the coefficients ``c`` (last axis: the bins; zero outside the band)."""
        w = self.window
        x, v = np.zeros_like(c), np.zeros_like(c)
        x[..., w] = -c[..., w] / self.omega**2
        v[..., w] = c[..., w] / (1j * self.omega)
        return x, v

    def draw(self, indices, workers: int = 1) -> tuple[np.ndarray, np.ndarray | None]:
        """The base accelerations (B, n, L) of the realisations ``indices``, of which the first
        steps + 1 samples are tₙ (under the envelope), and with ``absolute`` the offsets
        x_g,r − x_g,r₊₁, their rate and acceleration (B, 3, n − 1, L); ``workers``: FFT threads."""
        c = self.coefficients(indices)
        offsets = None
        if self.absolute:
            dc = c[:, :-1] - c[:, 1:]
            offsets = _series(np.stack([*self.antiderivatives(dc), dc], axis=1), self.length, workers)
        acc = _series(c, self.length, workers)
        if self.envelope is not None:
            acc[..., : self.steps + 1] *= self.envelope
        return acc, offsets


def _envelope(scene: Scene, dt: float, steps: int, delays=None) -> np.ndarray | None:
    """e(tₙ − τᵣ) (n, T), None for stationary motion (``delays``: the τᵣ, if known)."""
    if isinstance(scene.envelope, Stationary):
        return None
    t = np.arange(steps + 1) * dt
    delay = np.asarray(arrival_delays(scene) if delays is None else delays, dtype=float)
    return np.asarray(scene.envelope(jnp.asarray(t[None, :] - delay[:, None])), dtype=float)


def sample_base_motion(
    scene: Scene, dt: float, steps: int, seed: int, indices, length: int, record=None, absolute: bool = False,
    workers: int = 1, amplitudes: str = "auto",
) -> tuple[np.ndarray, np.ndarray | None]:
    """:meth:`BaseMotion.draw` of the realisations ``indices`` of ensemble ``seed``: the base
    accelerations (B, n, L), the first steps + 1 samples on tₙ = n dt, and with ``absolute`` the
    offsets of neighbouring bases (B, 3, n − 1, L), else None."""
    return BaseMotion(scene, dt, steps, length, seed, record, absolute, amplitudes=amplitudes).draw(indices, workers)


def sample_ground_motion(scene: Scene, dt: float, steps: int, seed: int, index: int, length: int,
                         amplitudes: str = "auto") -> GroundMotion:
    """Realisation ``index`` of ensemble ``seed``: the delayed base acceleration, velocity and
    displacement of every oscillator on tₙ = n dt, each (steps + 1, n) (stationary random motion;
    the one :func:`powerbalance._direct.simulate_direct` draws as that index with the same
    ``amplitudes``)."""
    if not isinstance(scene.envelope, Stationary):
        raise ValueError("displacements: 'absolute' takes stationary motion only (the base displacement of a modulated record is not the modulated displacement)")
    motion = BaseMotion(scene, dt, steps, length, seed, amplitudes=amplitudes)
    c = motion.coefficients([index])[0]
    x, v = motion.antiderivatives(c)
    series = _series(np.stack([c, v, x]), length)[..., : steps + 1]
    return GroundMotion(*(jnp.asarray(a.T) for a in series))
