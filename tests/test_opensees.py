"""The direct simulator against OpenSees (openseespy), one realisation at a time.

Both integrate the same equations by Newmark average acceleration on the same grid with the same
ground-motion samples, the direct simulator with ``contact_law="viscoelastic_gap"`` (OpenSees'
ViscoelasticGap does not cut the force at zero). The direct simulator's default integrator
(``"split"``) takes the contact force at the predicted state; at a quarter of the default step
it follows OpenSees to 3.4e-5–3.2e-3 of the largest displacement over 10 s of pounding and the
collision work per pair to 4.4e-5–7.8e-3 (the four cases below, on the default Gaussian draw;
``integrator="newmark"`` on the same draws: 2.8e-10–3.3e-3 and 1.2e-9–7.6e-3, the largest on
absolute displacements). Its ``integrator="newmark"`` solves the same
discrete equations as OpenSees except in the first step of a contact: the Kelvin–Voigt force
jumps there, and where the implicit step has no solution OpenSees halves the step while the
direct simulator caps the dashpot (``powerbalance._direct``, "Onset of contact"); the cap also
acts, slightly, on onsets where OpenSees converges, within δ < c_cδ̇dt²/m_i. On absolute
displacements the two differ also by the O((ωdt)²) by which Newmark on absolute displacements
(OpenSees, ``MultipleSupport``) differs from Newmark on displacements relative to the base.

No-tension against viscoelastic_gap (the direct simulator alone, measured with its implicit
Newmark step; reference scene, 1000 realisations of 30 s at the default dt, relative displacements): the cut lowers the collision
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


def _first_seed(name: str, displacements: str) -> int:
    """The first ensemble seed whose realisation 0 has contacts in at least three of the four
    pairs and no halved OpenSees step at a quarter of the default dt (the cases compared below;
    the seed depends on how the ground motion is drawn, not on the integrator)."""
    for seed in range(40):
        os_run = both(name, displacements, seed, integrator="split")[1]
        if os_run.halved_steps == 0 and np.sum(np.asarray(os_run.collision_work) > 0) >= 3:
            return seed
    raise AssertionError(f"no realisation of {name} ({displacements}) with contacts in three pairs among 40 seeds")


CASES = [("reference", "relative"), ("reference", "absolute"), ("narrow_gap", "relative"), ("narrow_gap", "absolute")]


@pytest.mark.parametrize("name, displacements", CASES)
def test_direct_simulator_matches_opensees(name, displacements):
    """Displacements relative to the base agree to 1 % of the largest, and the collision work
    of each pair (OpenSees: summed from the gap elements' stress and deformation) to 1 %."""
    jax_run, os_run = both(name, displacements, _first_seed(name, displacements))
    assert os_run.halved_steps == 0
    assert _displacement_difference(jax_run, os_run) < 1e-2
    w_jax, w_os = np.asarray(jax_run.collision_work[0]), np.asarray(os_run.collision_work)
    assert np.sum(w_os > 0) >= 3  # contacts in at least three of the four pairs
    np.testing.assert_allclose(w_jax, w_os, rtol=1e-2, atol=1e-12)


def test_implicit_newmark_is_opensees_discrete_equations():
    """integrator="newmark" at a quarter of the default step, relative displacements: the same
    discrete equations as OpenSees up to the onset cap (measured 2.8e-10 of the largest
    displacement and 1.2e-9 in the collision work on this draw, where it does not act; 1.5e-4 on
    narrow_gap, where it does), on a realisation with contacts in three pairs."""
    seed = _first_seed("reference", "relative")
    jax_run, os_run = both("reference", "relative", seed, integrator="newmark")
    assert _displacement_difference(jax_run, os_run) < 1e-4
    w_os = np.asarray(os_run.collision_work)
    np.testing.assert_allclose(jax_run.collision_work[0], w_os, rtol=1e-4, atol=1e-12)


def test_opensees_rejects_bad_input():
    with pytest.raises(ValueError, match="^displacements: "):
        simulate_opensees(pb.preset("reference"), 1.0, displacements="total")
    with pytest.raises(ValueError, match="^amplitudes: expected one of"):
        simulate_opensees(pb.preset("reference"), 1.0, amplitudes="rayleigh")
    with pytest.raises(ValueError, match="^t1: "):
        simulate_opensees(pb.preset("reference"), -1.0)
