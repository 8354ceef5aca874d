"""Seeded random valid scenes: the fuzz set of the robustness benchmark and its test.

The ranges are those of rows engineers meet, not those where the paper's approximations are
comfortable: unequal neighbours (|μ| up to 0.82, frequency ratios up to 2 and a little beyond),
gaps from 0.1 mm to half a metre, contacts from far softer to far stiffer than the buildings.
"""

from __future__ import annotations

import warnings

import numpy as np

from ._cases import HardCase
from ._scene import Scene, ValidityWarning

__all__ = ["random_case", "random_scene", "RANGES", "VALIDATION_RANGES", "validation_scene"]

# field: (low, high, how drawn); "log" is log-uniform. Stiffness: each neighbour within a factor
# 4 of the previous one. Band: f_lo is 0 half of the time, else uniform in [0, 3] Hz; f_hi is
# uniform in [max(f_lo, 0.5), 10] Hz.
RANGES = {
    "n": (1, 12, "integer"),
    "mass": (0.3, 3.0, "log"),
    "stiffness": (2.0, 200.0, "log"),
    "loss_factor": (0.005, 0.5, "log"),
    "gap": (1e-4, 0.5, "log"),
    "contact_stiffness": (1.0, 1e5, "log"),
    "contact_loss_factor": (0.0, 3.0, "uniform"),
    "psd": (1e-3, 10.0, "log"),
    "band": (0.0, 10.0, "see above"),
    "wave_speed": (0.1, 100.0, "log"),
    "t1": (5.0, 100.0, "log"),
}


def random_case(seed: int) -> HardCase:
    """A valid scene and a horizon drawn from :data:`RANGES` with ``numpy.random.default_rng(seed)``.
    The same seed gives the same case on every machine. The scene may lie outside the paper's
    comfortable ranges; its ``ValidityWarning`` is not raised here (the fuzz set asks for such
    rows on purpose)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(int(seed))

    def log(name: str, size=None):
        lo, hi, _ = RANGES[name]
        return 10.0 ** rng.uniform(np.log10(lo), np.log10(hi), size)

    n = int(rng.integers(RANGES["n"][0], RANGES["n"][1] + 1))
    mass = log("mass", n)
    k_lo, k_hi, _ = RANGES["stiffness"]
    stiffness = np.empty(n)
    stiffness[0] = log("stiffness")
    for r in range(1, n):
        lo, hi = max(k_lo, stiffness[r - 1] / 4), min(k_hi, stiffness[r - 1] * 4)
        stiffness[r] = 10.0 ** rng.uniform(np.log10(lo), np.log10(hi))
    f_lo = 0.0 if rng.uniform() < 0.5 else rng.uniform(0.0, 3.0)
    band = [f_lo, rng.uniform(max(f_lo, 0.5), RANGES["band"][1])]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidityWarning)
        scene = Scene(
            mass=mass, stiffness=stiffness, loss_factor=log("loss_factor", n), gap=log("gap", n - 1),
            contact_stiffness=log("contact_stiffness", n - 1),
            contact_loss_factor=rng.uniform(*RANGES["contact_loss_factor"][:2], n - 1),
            psd=log("psd"), band=band, wave_speed=log("wave_speed"), name=f"random {seed}",
        )
    return HardCase(f"random {seed}", scene, t1=float(log("t1")), why="fuzz set")


def random_scene(seed: int) -> Scene:
    """The scene of :func:`random_case` (without its horizon)."""
    return random_case(seed).scene


# The validation set of the second-moment model (benchmarks/validation.py): rows of the sizes and
# properties engineers meet, all within the range where a direct ensemble of 500 realisations of
# 60 s resolves each pair's collision work. field: (low, high, how drawn).
VALIDATION_RANGES = {
    "n": (2, 8, "integer"),
    "mass": (0.5, 2.0, "log"),
    "stiffness": (5.0, 30.0, "log"),
    "loss_factor": (0.05, 0.2, "log"),
    "gap": (0.005, 0.2, "log"),
    "contact_stiffness": (10.0, 1e4, "log"),
    "contact_loss_factor": (0.1, 2.0, "log"),
    "wave_speed": (0.5, 20.0, "log"),
}


def validation_scene(seed: int) -> Scene:
    """A row drawn from :data:`VALIDATION_RANGES` with ``numpy.random.default_rng(seed)``: unequal
    masses and stiffnesses per oscillator (each log-uniform), one gap, contact stiffness, contact
    loss factor and wave speed per row, and the reference's excitation (G = 0.1 (m/s²)²/Hz over
    [0, 5] Hz). The same seed gives the same row on every machine."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    r = VALIDATION_RANGES

    def log(name: str, size=None):
        lo, hi, _ = r[name]
        return 10.0 ** rng.uniform(np.log10(lo), np.log10(hi), size)

    n = int(rng.integers(r["n"][0], r["n"][1] + 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidityWarning)
        return Scene(
            mass=log("mass", n), stiffness=log("stiffness", n), loss_factor=log("loss_factor", n), gap=float(log("gap")),
            contact_stiffness=float(log("contact_stiffness")), contact_loss_factor=float(log("contact_loss_factor")),
            psd=0.1, band=[0.0, 5.0], wave_speed=float(log("wave_speed")), name=f"validation {seed}", n=n,
        )
