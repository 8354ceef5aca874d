"""The named hard scenes (powerbalance.hard_cases), each with the default solver and settings."""

import functools
import warnings

import numpy as np
import pytest

import powerbalance as pb

CASES = {c.name: c for c in pb.hard_cases()}


@functools.lru_cache(maxsize=None)
def solved(name):
    case = CASES[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        # The default budget (one compile per row length, shared); the case's own is checked below.
        return pb.simulate(case.scene, case.t1, energy0=case.energy0, n_save=201)


# The two costliest rows (a compile each, 26–27 s on the 2-core machine) run with the slow tests.
SLOW_CASES = ("n = 500", "random 0", "unequal pair k = [60, 25]",  # each pays a compile of its own (14 s and more on 2 cores)
              "horizon 1e4 s",  # a long solve, 27.7 s of the default run (5:38 with the damage tests, over its 5 minutes)
              "gap never closes",  # 24.8 s likewise; its closed forms stay in the default run
              "contact stiffness 1e6 N/m",  # 16.4 s (a stiff compile of its own): the default run's stiff
              # solves are "random 1" here (auto switches; CVODE BDF agrees) and test_auto's fail-fast explicit solve
              "|mu| = 0.3",  # 19.1 s (the default run measured 5:33-5:43 in .ci/run with it)
              "frequency ratio 2")  # 14.0 s (the default run measured 5:30 on a quiet clean clone): all its tests are slow


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CASES else n for n in CASES])
def test_hard_case_is_solved_cleanly(name):
    case, r = CASES[name], solved(name)
    assert r.status == 0 and r.steps <= case.step_budget
    for field in ("energy", "phase", "collision_work", "internal_work", "input_work"):
        assert np.all(np.isfinite(np.asarray(getattr(r, field)))), field
    e = np.asarray(r.energy)
    scale = max(float(np.sum(r.input_work[-1])), float(np.sum(e[0])), 1e-12)
    assert e.min() >= -1e-12 * scale
    for field in ("collision_work", "internal_work"):
        assert np.all(np.diff(np.asarray(getattr(r, field)), axis=0) >= -1e-9 * scale), field
    assert np.max(np.abs(np.asarray(r.balance_error))) <= 1e-9 * scale
    if name in ("random 1", "|mu| = 0.3"):  # pinned phases: the default (auto) hands over to its implicit method
        assert r.switches >= 1 and r.stiff_steps > 0


def _free(scene, t, e0=0.0):
    lam = np.asarray(scene.loss_factor) * np.sqrt(np.asarray(scene.stiffness) / np.asarray(scene.mass))
    p = np.asarray(pb.PowerBalance(scene).input_power())
    return p / lam * (1 - np.exp(-lam * t)) + e0 * np.exp(-lam * t)


@pytest.mark.parametrize("name", ["gap never closes", "no excitation", "n = 1"])
def test_closed_forms(name):
    case = CASES[name]
    r = pb.simulate(case.scene, case.t1, energy0=case.energy0, rtol=1e-12, atol=1e-15, n_save=13)
    t = np.asarray(r.ts)[:, None]
    e0 = 0.0 if case.energy0 is None else np.asarray(case.energy0)
    np.testing.assert_allclose(np.asarray(r.energy)[1:], _free(case.scene, t, e0)[1:], rtol=1e-8)


def test_grazing_case_barely_collides():
    r = solved("grazing")
    ratio = np.asarray(r.difference_energy) / np.asarray(r.model.threshold)
    assert abs(ratio.max() - 1) < 1e-3
    assert float(r.total_collision_work[-1]) < 1e-5 * float(solved("gap 1e-4 m").total_collision_work[-1])


def test_identical_oscillators_never_build_difference_energy():
    """ω̂ = 0: no drift, so Ê is changed by nothing but collisions; the phase only shrinks as
    energy enters in phase (docs/model.md § 5.3), and no collision ever happens."""
    r = solved("identical oscillators")
    e_hat = np.asarray(r.difference_energy)
    t = np.asarray(r.ts)
    late = t >= 1.0
    assert np.ptp(e_hat[late], axis=0).max() < 1e-2 * e_hat[late].max()
    assert e_hat.max() < 1e-3 * float(r.model.threshold[0])
    assert float(r.total_collision_work[-1]) < 1e-12


def test_no_internal_damping_dissipates_only_in_collisions():
    """η = 0: no hysteresis, and the oscillators' share of the collision loss (Appendix A,
    η_i k_i/(η_i k_i + η_c k_c)) is zero, so every joule dissipated is collision work."""
    r = solved("no internal damping")
    assert float(np.max(np.abs(r.internal_work))) == 0.0
    stored = float(np.sum(r.energy[-1] - r.energy[0]))
    assert float(np.sum(r.collision_work[-1])) == pytest.approx(float(np.sum(r.input_work[-1])) - stored, rel=1e-12)


def test_band_leaves_oscillators_unexcited():
    r = solved("band leaves oscillators 1 and 4 out")
    win = np.asarray(r.input_work[-1])
    assert win[0] == 0 and win[3] == 0 and win[1] > 0
    assert float(r.energy[-1, 0]) > 0  # fed by its neighbour through the collisions


# "|mu| = 0.3": 15.8 s of CVODE steps (a host callback per evaluation) in the default suite, with the slow ones
@pytest.mark.parametrize("name", [pytest.param("|mu| = 0.3", marks=pytest.mark.slow), "random 1"])
def test_stiff_cases_recommended_solver_agrees(name):
    """The README recommends CVODE BDF for the stiff cases: it must give the default's answer
    (collision work to 1e-5 at these tolerances) and keep the books."""
    pytest.importorskip("sksundae")
    case = CASES[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        r = pb.simulate(case.scene, case.t1, solver="cvode-BDF", rtol=1e-9, atol=1e-12, n_save=201)
    ref = solved(name)
    w, w_ref = float(r.total_collision_work[-1]), float(ref.total_collision_work[-1])
    assert abs(w - w_ref) <= 1e-5 * w_ref
    scale = float(np.sum(r.input_work[-1]))
    assert np.max(np.abs(np.asarray(r.balance_error))) <= 1e-9 * scale
