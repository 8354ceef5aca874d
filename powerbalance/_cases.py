"""Named hard scenes: where a solver or the model is most likely to break.

One list, shared by the tests (``tests/test_hard_cases.py``) and any benchmark, so that both
speak of the same scenes. Each case is a scene, a horizon, optional initial energies, and the
step budget within which the default solver must finish.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._io import preset
from ._scene import Scene

__all__ = ["HardCase", "hard_cases"]

# The uniform gap at which the largest difference energy of the reference scene over 12 s just
# reaches its threshold (bisection on max Ê/Ŝ₀ − 1 to 1e-9, default solver and widths).
GRAZING_GAP = 0.2324810611


@dataclasses.dataclass(frozen=True)
class HardCase:
    name: str
    scene: Scene
    t1: float = 12.0
    energy0: tuple[float, ...] | None = None
    step_budget: int = 5_000
    why: str = ""


def _row(n: int, **over) -> Scene:
    ref = preset("reference")
    k = np.resize(np.asarray(ref.stiffness), n)
    values = dict(mass=1.0, stiffness=k, loss_factor=0.1, gap=0.1, contact_stiffness=100.0, contact_loss_factor=1.0,
                  psd=0.1, band=[0.0, 5.0], wave_speed=1.0, name=f"row of {n}")
    values.update(over)
    return Scene(**values)


def _random(seed: int) -> Scene:
    """Parameters drawn over the valid ranges (|μ| ≤ 0.3, frequency ratios within [1/2, 2])."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    mass = rng.uniform(0.8, 1.2, n)
    return Scene(
        mass=mass, stiffness=mass * rng.uniform(9.0, 15.0, n), loss_factor=rng.uniform(0.0, 0.3, n),
        gap=10.0 ** rng.uniform(-3, -0.7, n - 1), contact_stiffness=10.0 ** rng.uniform(-1, 5, n - 1),
        contact_loss_factor=rng.uniform(0.0, 3.0, n - 1), psd=rng.uniform(0.0, 0.3), band=[0.0, 5.0],
        wave_speed=rng.uniform(0.3, 5.0), name=f"random {seed}",
    )


def hard_cases() -> list[HardCase]:
    """The named hard scenes (reference scene unless said otherwise)."""
    ref = preset("reference")
    return [
        HardCase("gap 1e-4 m", ref.replace(gap=1e-4, name="gap 1e-4"), why="constant light contact"),
        HardCase("gap never closes", ref.replace(gap=100.0, name="wide gap"), why="no collisions: closed form"),
        HardCase("contact stiffness 1e6 N/m", ref.replace(contact_stiffness=1e6, name="stiff contact"), why="short contacts"),
        HardCase("contact stiffness 0.1 N/m", ref.replace(contact_stiffness=0.1, name="soft contact 0.1")),
        HardCase("contact loss factor 0", ref.replace(contact_loss_factor=0.0, name="lossless contact")),
        HardCase("contact loss factor 10", ref.replace(contact_loss_factor=10.0, name="very lossy contact")),
        HardCase("grazing", ref.replace(gap=GRAZING_GAP, name="grazing"), why="max Ê just reaches Ŝ₀"),
        HardCase("|mu| = 0.3", _row(5, mass=[1.3, 0.7, 1.3, 0.7, 1.3], stiffness=[13.0, 9.8, 15.6, 7.0, 13.0], name="mu 0.3"),
                 step_budget=20_000, why="validity edge of eq. (48); a pinned phase makes it stiff"),
        HardCase("unequal pair k = [60, 25]", Scene(
            mass=[1.0, 1.0], stiffness=[60.0, 25.0], loss_factor=np.asarray(ref.loss_factor)[:2], gap=[0.01],
            contact_stiffness=np.asarray(ref.contact_stiffness)[:1], contact_loss_factor=np.asarray(ref.contact_loss_factor)[:1],
            psd=ref.psd, band=[1.0, 2.0], wave_speed=ref.wave_speed, name="unequal pair"),
                 why="no ValidityWarning, yet a pinned phase: the former default (Tsit5) ran out of 10⁵ steps at 11 s"),
        HardCase("frequency ratio 2", _row(5, stiffness=[10.0, 40.0, 10.0, 40.0, 10.0], name="ratio 2"),
                 why="validity edge of §3.1"),
        HardCase("identical oscillators", ref.replace(stiffness=12.0, name="identical"), why="ω̂ = 0: the phase never drifts"),
        HardCase("no internal damping", ref.replace(loss_factor=0.0, name="undamped"), why="only collisions dissipate"),
        HardCase("no excitation", ref.replace(psd=0.0, gap=100.0, name="free decay"), energy0=(0.05, 0.02, 0.04, 0.01, 0.03),
                 why="decay from an initial energy: closed form"),
        HardCase("band leaves oscillators 1 and 4 out", ref.replace(band=[0.55, 5.0], name="partial band")),
        HardCase("n = 1", _row(1, gap=[], contact_stiffness=[], contact_loss_factor=[], name="single"), why="no pairs"),
        HardCase("n = 2", _row(2, name="pair")),
        HardCase("n = 500", _row(500, name="row of 500"), step_budget=20_000),
        HardCase("horizon 1e4 s", ref.replace(name="long"), t1=1e4, step_budget=100_000),
        *(HardCase(f"random {seed}", _random(seed), step_budget=50_000, why="unequal neighbours: pinned phases are stiff")
          for seed in range(2)),
    ]
