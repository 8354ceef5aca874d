"""Shared pieces: each solve below runs (and compiles) once per test session."""

from __future__ import annotations

import functools

import powerbalance as pb

PRESETS = ("reference", "narrow_gap", "soft_contact", "low_contact_damping")
T1 = 12.0


@functools.lru_cache(maxsize=None)
def adaptive(name: str, t1: float = T1, n_save: int = 1201) -> pb.Result:
    """The default adaptive solve of a preset."""
    return pb.simulate(pb.preset(name), t1, n_save=n_save)


@functools.lru_cache(maxsize=None)
def reference_solution(name: str, t1: float = T1) -> pb.Result:
    """A tight Dopri8 solve (rtol 1e-11) of a preset."""
    return pb.simulate(pb.preset(name), t1, solver="dopri8", rtol=1e-11, atol=1e-14, n_save=2)


@functools.lru_cache(maxsize=None)
def paper(name: str, refinement: int = 1, rates: str = "printed", phase_drift: float = 2.0,
          phase_update: str = "cosine", t1: float = T1, n_save: int = 2) -> pb.Result:
    scheme = pb.PaperScheme(refinement=refinement, rates=rates, phase_drift=phase_drift, phase_update=phase_update)
    return pb.simulate(pb.preset(name), t1, solver=scheme, n_save=n_save)
