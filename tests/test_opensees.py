"""The direct simulator against OpenSees (openseespy), one realisation at a time.

Both integrate the same equations by Newmark average acceleration on the same grid with the same
ground-motion samples, the direct simulator with ``contact_law="viscoelastic_gap"`` (OpenSees'
ViscoelasticGap does not cut the force at zero). The direct simulator's default integrator
(``"split"``) takes the contact force at the predicted state; at a quarter of the default step
it follows OpenSees to 2e-5–7e-4 of the largest displacement over 10 s of pounding and the
collision work per pair to 1e-4–1.6e-3 (the cases below). Its ``integrator="newmark"`` solves
the same discrete equations as OpenSees except in the first step of a contact: the Kelvin–Voigt force jumps there, and where the implicit step
has no solution OpenSees halves the step while the direct simulator caps the dashpot
(``powerbalance._direct``, "Onset of contact"); the cap also acts, slightly, on onsets where
OpenSees converges, within δ < c_cδ̇dt²/m_i. At the default step (1/50 of the contact period)
the realisations below differ by 0.05–1.1 % of the largest displacement and by up to 2 % in a
pair's collision work, mostly from this; at a quarter of it they agree to 1e-9 (relative
displacements: the same discrete equations) or to the O((ωdt)²), 3e-5, by which Newmark on
absolute displacements (OpenSees, ``MultipleSupport``) differs from Newmark on displacements
relative to the base (the direct simulator), and the collision work to 3e-4 or better.

No-tension against viscoelastic_gap (the direct simulator alone; reference scene, 1000
realisations of 30 s at the default dt, relative displacements): the cut lowers the collision
work per pair by 21 %, 21 %, 13 % and 20 % (total 0.372 J against 0.454 J, −18 %; 95 %
intervals about ±3 % of each). Without the cut the dashpot also takes work while it pulls the
parting pair back; the pair parts faster with the cut (energy-weighted restitution
√(Σ½m_iδ̇_out²/Σ½m_iδ̇_in²) 0.60 against 0.44), and the collision rates barely change.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

try:  # openseespy raises RuntimeError, not ImportError, where BLAS or LAPACK is missing
    import openseespy.opensees  # noqa: F401
except (ImportError, RuntimeError) as e:
    pytest.skip(f"openseespy cannot be imported ({e}); CI installs it with libblas3 and liblapack3",
                allow_module_level=True)

import powerbalance as pb  # noqa: E402
from powerbalance._direct import default_time_step, simulate_direct  # noqa: E402
from powerbalance._direct._opensees import simulate_opensees  # noqa: E402

T1 = 10.0


@functools.lru_cache(maxsize=None)
def both(name: str, displacements: str, seed: int, refine: float = 4.0, integrator: str = "split", **changes):
    scene = pb.preset(name)
    if changes:
        scene = scene.replace(**changes)
    dt = default_time_step(scene) / refine
    os_run = simulate_opensees(scene, T1, seed=seed, dt=dt, displacements=displacements)
    jax_run = simulate_direct(
        scene, T1, realizations=1, seed=seed, dt=dt, contact_law="viscoelastic_gap",
        displacements=displacements, save_every=1, progress=False, integrator=integrator,
    )
    return jax_run, os_run


def _displacement_difference(jax_run, os_run) -> float:
    u_jax, u_os = np.asarray(jax_run.displacement[0]), np.asarray(os_run.displacement)
    assert u_jax.shape == u_os.shape
    return float(np.max(np.abs(u_jax - u_os)) / np.max(np.abs(u_os)))


def test_linear_models_are_the_same_equations():
    """Gaps that never close, relative displacements: the two codes agree to round-off."""
    jax_run, os_run = both("reference", "relative", 0, 1.0, gap=10.0)
    assert _displacement_difference(jax_run, os_run) < 1e-10
    assert np.all(np.asarray(os_run.collision_work) == 0)


# (scene, displacements, seed): realisations with contacts in most pairs and no halved
# OpenSees step at a quarter of the default dt (module docstring)
CASES = [
    ("reference", "relative", 0),
    ("reference", "absolute", 2),
    ("narrow_gap", "relative", 0),
    ("narrow_gap", "absolute", 1),
]


@pytest.mark.parametrize("name, displacements, seed", CASES)
def test_direct_simulator_matches_opensees(name, displacements, seed):
    """Displacements relative to the base agree to 1 % of the largest, and the collision work
    of each pair (OpenSees: summed from the gap elements' stress and deformation) to 1 %."""
    jax_run, os_run = both(name, displacements, seed)
    assert os_run.halved_steps == 0
    assert _displacement_difference(jax_run, os_run) < 1e-2
    w_jax, w_os = np.asarray(jax_run.collision_work[0]), np.asarray(os_run.collision_work)
    assert np.sum(w_os > 0) >= 3  # contacts in at least three of the four pairs
    np.testing.assert_allclose(w_jax, w_os, rtol=1e-2, atol=1e-12)


def test_implicit_newmark_is_opensees_discrete_equations():
    """integrator="newmark" at a quarter of the default step, relative displacements: the same
    discrete equations as OpenSees on a realisation with contacts in every pair where the onset
    cap does not act (measured 2.9e-10 of the largest displacement and 2.5e-9 in the collision
    work; on narrow_gap, seed 0, the cap acts and they differ by 1.9e-5 and 2.9e-5)."""
    jax_run, os_run = both("reference", "relative", 0, integrator="newmark")
    assert os_run.halved_steps == 0 and np.all(np.asarray(os_run.collision_work) > 0)
    assert _displacement_difference(jax_run, os_run) < 1e-8
    np.testing.assert_allclose(jax_run.collision_work[0], os_run.collision_work, rtol=1e-7)


def test_opensees_rejects_bad_input():
    with pytest.raises(ValueError, match="^displacements: "):
        simulate_opensees(pb.preset("reference"), 1.0, displacements="total")
    with pytest.raises(ValueError, match="^t1: "):
        simulate_opensees(pb.preset("reference"), -1.0)
