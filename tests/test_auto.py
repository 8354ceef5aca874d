"""The default solver, "auto" (solvers/auto.py): Tsit5 while the row is not stiff, Rodas5P while a
pinned phase holds h·ρ beyond Tsit5's stability limit; and what simulate builds on it (the step
budget that fails fast, the width check)."""

import functools
import warnings

import numpy as np
import pytest

import powerbalance as pb
from helpers import PRESETS

HARD = {c.name: c for c in pb.hard_cases()}


@functools.lru_cache(maxsize=None)
def solve(name, solver="auto", **options):
    case = HARD[name] if name in HARD else pb.HardCase(name, pb.preset(name), 12.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        return pb.simulate(case.scene, case.t1, solver=solver, n_save=121, width_check=False, **dict(options))


def test_reference_never_switches():
    r = solve("reference")
    assert r.switches == 0 and r.stiff_steps == 0
    assert r.steps < 200  # 164 measured (Tsit5 alone: 163)


NOT_STIFF = [name for name in HARD if name not in ("|mu| = 0.3", "random 0", "random 1", "n = 500", "horizon 1e4 s",
                                                   "unequal pair k = [60, 25]")]  # Tsit5 fails on the last


SOFT = "contact stiffness 0.1 N/m"
FORMER = [
    *PRESETS,
    *(pytest.param(name, marks=pytest.mark.xfail(
        strict=True, reason="2.0e-8 relative (1.1e-10 J) on pairs 2-3 and 3-4, measured: round-off spread to the "
        "size of rtol 1e-8 by the accept/reject decisions")) if name == SOFT
      else pytest.param(name, marks=pytest.mark.slow) if name == "n = 2"  # a compile of its own, 28 s
      # 17.8 s in the default suite (the default run measured 5:36, over its 5 minutes); the
      # same scene's closed forms and clean solve stay there (test_hard_cases)
      else pytest.param(name, marks=pytest.mark.slow) if name == "gap never closes"
      else pytest.param(name, marks=pytest.mark.slow) if name == "contact stiffness 1e6 N/m"  # 14.6 s, likewise
      else pytest.param(name, marks=pytest.mark.slow) if name == "frequency ratio 2"  # 26.2 s loaded (its clean solve is slow too)
      else name for name in NOT_STIFF),
]


@pytest.mark.parametrize("name", FORMER)
def test_same_answers_as_the_former_default(name):
    """Where the former default (Tsit5) finished, auto's answer is its answer: without a switch
    its steps are Tsit5's, compiled in another program and so round-off apart; with a short
    stiff stretch (gap never closes, contact stiffness 1e6, frequency ratio 2: 7-10 implicit
    steps) the difference stays within the tolerance. The collision work of every pair agrees to
    1e-8 relative (measured: at most 2.1e-9), or to 1e-12 of the input work on a pair that barely
    collides (grazing: 3e-13 J apart on a pair with 2e-7 J, 1.4e-6 of its own value)."""
    a, b = solve(name), solve(name, "tsit5", max_steps=100_000)
    wa, wb = np.asarray(a.collision_work[-1]), np.asarray(b.collision_work[-1])
    np.testing.assert_allclose(wa, wb, rtol=1e-8, atol=1e-12 * float(np.sum(b.input_work[-1])))


# |mu| = 0.3: 28.7 s of the default run (6:02 on a clean clone, over its 5 minutes); random 1: 25.4 s
# (5:30 on a quiet clean clone): both with the slow tests. The default run keeps the switch on
# random 1 (test_hard_cases: the clean solve asserts it, and CVODE BDF agrees where installed)
@pytest.mark.parametrize("name", [pytest.param("|mu| = 0.3", marks=pytest.mark.slow), pytest.param("random 1", marks=pytest.mark.slow)])
def test_stiff_case_switches_and_agrees_with_rodas5p(name):
    """A pinned phase: auto hands over to Rodas5P, and its answer is Rodas5P's alone to the
    tolerance (collision work to 1e-5 at rtol 1e-9), with the books closed."""
    r = solve(name, rtol=1e-9, atol=1e-12)
    assert r.switches >= 1 and r.stiff_steps > 0
    ref = solve(name, "rodas5p", rtol=1e-9, atol=1e-12)
    w, w_ref = float(r.total_collision_work[-1]), float(ref.total_collision_work[-1])
    assert abs(w - w_ref) <= 1e-5 * w_ref
    scale = float(np.sum(r.input_work[-1]))
    assert np.max(np.abs(np.asarray(r.balance_error))) <= 1e-9 * scale


def test_explicit_solver_fails_fast_and_names_the_stiff_pair():
    """Tsit5 on a stiff row stops at its scene-derived budget (2¹³ steps here, not 10⁵), and
    the message names the pinned pair and the fix."""
    case = HARD["|mu| = 0.3"]
    budget = pb.step_budget(case.scene, case.t1, "tsit5")
    assert budget == 2**13
    with pytest.raises(pb.SolveError, match=r"max_steps = 8192.*the phase of pair \d-\d is stiff.*solver='auto'"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pb.ValidityWarning)
            pb.simulate(case.scene, case.t1, solver="tsit5", n_save=2)


def test_step_budget_scales_with_the_cycles():
    ref = pb.preset("reference")
    assert pb.step_budget(ref, 12.0, "tsit5") == 2**13  # 12 s x 0.6 Hz x 1000 < 8192
    assert pb.step_budget(ref, 1e4, "tsit5") == 2**23  # 5.95e6 steps -> the next power of two
    assert pb.step_budget(ref, 12.0, "auto") == pb.step_budget(ref, 1e4, "rodas5p") == 2**22


def test_width_check_on_the_reference_is_flat():
    """The reference has no pinned phase: its collision work moves 1.7e-4 relative at a tenth of
    the phase width (measured), and no warning is raised."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", pb.ValidityWarning)
        r = pb.simulate(pb.preset("reference"), 12.0, width_check=True, n_save=2)
    assert 0 < abs(r.width_change) < 1e-3
    assert np.isnan(pb.simulate(pb.preset("reference"), 12.0, n_save=2).width_change)  # not pinned: not checked


@pytest.mark.slow  # over 12 s on 2 cores: the default suite stays within 5 minutes
def test_width_check_warns_on_a_width_dependent_row():
    """A fuzz row whose pinned phase makes the collision work width-dependent: −13 % at a tenth
    of the width (measured), above WIDTH_TOLERANCE, so the default run warns, at the caller's line."""
    case = pb.random_case(912)
    with pytest.warns(pb.ValidityWarning, match=r"collision work changes by -1\d(\.\d)? % when phase_width") as seen:
        r = pb.simulate(case.scene, case.t1, n_save=2)
    assert r.stiff_steps > 0 and -0.2 < r.width_change < -pb.WIDTH_TOLERANCE
    assert any(w.filename == __file__ for w in seen)


def test_width_check_argument_is_checked():
    with pytest.raises(ValueError, match="width_check: expected None, True or False, got 'yes'"):
        pb.simulate(pb.preset("reference"), 1.0, width_check="yes")
