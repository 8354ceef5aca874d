"""Spectra of the base acceleration: the shape S(f) of the one-sided PSD G(f) = G₀ S(f) ((m/s²)²/Hz).

The scene's ``psd`` is the level G₀ and its ``band = [f_lo, f_hi]`` cuts every spectrum (G = 0
outside it: the direct simulator draws components inside the band only). Each spectrum is a
small ``equinox.Module`` whose :meth:`~Spectrum.shape` is a pure JAX function of the frequency,
differentiable in its parameters. ``docs/model.md`` § 12 writes them out.
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

__all__ = ["Spectrum", "WhiteNoise", "KanaiTajimi", "CloughPenzien", "TableSpectrum", "SPECTRA"]


def _positive(owner: str, name: str, value: Any, strict: bool = True) -> Array:
    """A float64 scalar, checked where it is concrete (the one-line error names the parameter)."""
    if isinstance(value, jax.core.Tracer):
        return jnp.asarray(value, dtype=float)
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ValueError(f"{owner} {name}: expected a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner} {name}: expected a number, got {value!r}") from None
    if not math.isfinite(x) or (x <= 0 if strict else x < 0) or x > 1e100:
        rule = "> 0" if strict else ">= 0"
        raise ValueError(f"{owner} {name}: must be finite and {rule}, got {value!r}")
    return jnp.float64(x)


class Spectrum(eqx.Module):
    """The dimensionless shape S(f) of a one-sided base-acceleration PSD G(f) = G₀ S(f)."""

    name = "spectrum"

    def shape(self, f: Float[ArrayLike, "*f"]) -> Float[Array, "*f"]:
        raise NotImplementedError

    def density(self, f: Float[ArrayLike, "*f"], level: Float[ArrayLike, ""], band: Float[ArrayLike, " 2"]) -> Float[Array, "*f"]:
        """G(f) = G₀ S(f) inside the band, 0 outside ((m/s²)²/Hz)."""
        f = jnp.asarray(f, dtype=float)
        inside = (f >= band[0]) & (f <= band[1])
        return jnp.where(inside, level * self.shape(f), 0.0)

    def breakpoints(self) -> Float[Array, " k"]:
        """Frequencies (Hz) where the quadrature of a stationary integral puts panel edges: the
        spectrum's peaks and kinks (none for a smooth, flat spectrum)."""
        return jnp.zeros((0,))

    def to_dict(self) -> dict[str, Any]:
        return {"spectrum": self.name}


class WhiteNoise(Spectrum):
    """S = 1: band-limited white noise (the paper's eq. 2; the default)."""

    name = "white"

    def shape(self, f):
        return jnp.ones_like(jnp.asarray(f, dtype=float))


def _filter_breaks(frequency: Array, damping: Array) -> Array:
    """Panel edges about a second-order filter's peak: f(1 ± ζ·4ʲ), j = 0 … 5, clipped at 0."""
    levels = 4.0 ** np.arange(6)
    scale = jnp.concatenate([1 - damping * levels, jnp.ones(1), 1 + damping * levels])
    return jnp.maximum(frequency * scale, 0.0)


class KanaiTajimi(Spectrum):
    """The Kanai–Tajimi filter of white bedrock motion of level G₀ through a soil layer of
    frequency f_g (``ground_frequency``, Hz) and damping ratio ζ_g (``ground_damping``):

        S(f) = (1 + 4ζ_g² r²) / ((1 − r²)² + 4ζ_g² r²),   r = f/f_g.

    S(0) = 1, S → 4ζ_g²/r² as f → ∞; firm soil is about f_g = 2.5 Hz, ζ_g = 0.6."""

    ground_frequency: Float[Array, ""]
    ground_damping: Float[Array, ""]
    name = "kanai-tajimi"

    def __init__(self, ground_frequency: Any, ground_damping: Any):
        self.ground_frequency = _positive("kanai-tajimi", "ground_frequency", ground_frequency)
        self.ground_damping = _positive("kanai-tajimi", "ground_damping", ground_damping)

    def shape(self, f):
        r2 = (jnp.asarray(f, dtype=float) / self.ground_frequency) ** 2
        z2 = 4 * self.ground_damping**2 * r2
        return (1 + z2) / ((1 - r2) ** 2 + z2)

    def breakpoints(self):
        return _filter_breaks(self.ground_frequency, self.ground_damping)

    def to_dict(self):
        return {"spectrum": self.name, "ground_frequency": float(self.ground_frequency), "ground_damping": float(self.ground_damping)}


class CloughPenzien(KanaiTajimi):
    """Kanai–Tajimi times the Clough–Penzien high-pass filter of frequency f_f
    (``high_pass_frequency``, Hz) and damping ζ_f (``high_pass_damping``),

        S(f) = S_KT(f) · r_f⁴ / ((1 − r_f²)² + 4ζ_f² r_f²),   r_f = f/f_f,

    which goes as f⁴ at f → 0, so that the ground velocity and displacement have finite
    variance (∫ G/ω² and ∫ G/ω⁴ converge at 0)."""

    high_pass_frequency: Float[Array, ""]
    high_pass_damping: Float[Array, ""]
    name = "clough-penzien"

    def __init__(self, ground_frequency: Any, ground_damping: Any, high_pass_frequency: Any, high_pass_damping: Any):
        super().__init__(ground_frequency, ground_damping)
        self.high_pass_frequency = _positive("clough-penzien", "high_pass_frequency", high_pass_frequency)
        self.high_pass_damping = _positive("clough-penzien", "high_pass_damping", high_pass_damping)

    def shape(self, f):
        r2 = (jnp.asarray(f, dtype=float) / self.high_pass_frequency) ** 2
        high_pass = r2 * r2 / ((1 - r2) ** 2 + 4 * self.high_pass_damping**2 * r2)
        return super().shape(f) * high_pass

    def breakpoints(self):
        return jnp.concatenate([super().breakpoints(), _filter_breaks(self.high_pass_frequency, self.high_pass_damping)])

    def to_dict(self):
        return {**super().to_dict(), "high_pass_frequency": float(self.high_pass_frequency),
                "high_pass_damping": float(self.high_pass_damping)}


class TableSpectrum(Spectrum):
    """A user's table of points (fₖ, Sₖ): S linear between them and zero outside [f₀, f_K]. With
    the scene's level G₀ = 1 the values are G itself ((m/s²)²/Hz), as a recorded motion's Welch
    estimate gives them."""

    frequencies: Float[Array, " k"]
    values: Float[Array, " k"]
    name = "table"

    def __init__(self, frequencies: Any, values: Any):
        if isinstance(frequencies, jax.core.Tracer) or isinstance(values, jax.core.Tracer):
            self.frequencies, self.values = jnp.asarray(frequencies, float), jnp.asarray(values, float)
            return
        for name, v in (("frequencies", frequencies), ("values", values)):
            items = v if isinstance(v, (list, tuple)) else []
            if isinstance(v, (str, bytes)) or any(isinstance(x, (str, bytes, bool)) for x in items):
                raise ValueError(f"table {name}: expected a list of numbers, got {v!r}")
        try:
            f = np.asarray(frequencies, dtype=float)
            g = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"table: expected lists of numbers, got frequencies={frequencies!r}, values={values!r}") from None
        if f.ndim != 1 or f.size < 2 or g.shape != f.shape:
            raise ValueError(f"table: frequencies and values must be two lists of the same length >= 2, got {f.shape} and {g.shape}")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(g))):
            raise ValueError("table: frequencies and values must be finite")
        if f[0] < 0 or np.any(np.diff(f) <= 0):
            i = int(np.argmax(np.diff(f) <= 0)) + 1 if f[0] >= 0 else 0
            raise ValueError(f"table frequencies[{i}]: must be >= 0 and increasing, got {float(f[i])!r}")
        if np.any(g < 0):
            i = int(np.argmax(g < 0))
            raise ValueError(f"table values[{i}]: must be >= 0, got {float(g[i])!r}")
        self.frequencies, self.values = jnp.asarray(f), jnp.asarray(g)

    def shape(self, f):
        return jnp.interp(jnp.asarray(f, dtype=float), self.frequencies, self.values, left=0.0, right=0.0)

    def breakpoints(self):
        return self.frequencies

    def to_dict(self):
        return {"spectrum": self.name, "frequencies": np.asarray(self.frequencies).tolist(),
                "values": np.asarray(self.values).tolist()}


# scene-file name -> (class, its parameters in order)
SPECTRA: dict[str, tuple[type, tuple[str, ...]]] = {
    "white": (WhiteNoise, ()),
    "kanai-tajimi": (KanaiTajimi, ("ground_frequency", "ground_damping")),
    "clough-penzien": (CloughPenzien, ("ground_frequency", "ground_damping", "high_pass_frequency", "high_pass_damping")),
    "table": (TableSpectrum, ("frequencies", "values")),
}
