"""The two integrators: the adaptive diffrax solve and the paper's fixed-step scheme."""

import numpy as np
import pytest

import powerbalance as pb
from helpers import paper, reference_solution

REF = pb.preset("reference")
KS = (1, 2, 4, 8, 16, 32, 64, 128, 256)


def _total(r):
    return float(r.total_collision_work[-1])


def test_paper_scheme_converges_at_first_order():
    """With the model's options (one rate per collision, drift ω̂, the θ̂ equation), the §4
    scheme and the adaptive solve differ only as integrators: the error in total collision work
    at t₁ = 12 s falls as 1/K."""
    exact = _total(reference_solution("reference"))
    errors = np.array([abs(_total(paper("reference", K, "model", 1.0, "phase")) - exact) / exact for K in KS])
    order = -np.polyfit(np.log(KS), np.log(errors), 1)[0]
    assert 0.9 < order < 1.15, (order, errors)
    assert errors[-1] < 2e-4
    local = np.log2(errors[:-1] / errors[1:])
    assert np.all(local > 0.8), local


def test_paper_scheme_steps_at_the_mean_half_cycle():
    """dt is the mean of tᵣ recomputed each step: π/ω_i without contact (14 steps in 12 s for a
    gap that never closes), shorter once the contacts shorten the half cycles."""
    free = pb.simulate(REF.replace(gap=100.0), 12.0, solver="paper", n_save=2)
    mean_free = float(np.mean(np.pi / np.sqrt(np.array([140 / 24, 168 / 26, 120 / 22, 140 / 24]) / 0.5)))
    assert free.steps == int(np.ceil(12.0 / mean_free))
    r = paper("reference", 1)
    assert r.steps > 2 * free.steps  # contact shortens the step
    assert paper("reference", 4).steps >= 4 * r.steps - 8


def test_paper_scheme_as_printed_reports_its_books_defect():
    """Printed rates: collision r leaves oscillator r and enters r+1 at different rates, so
    the books do not close; the one-rate model closes them to round-off."""
    printed = paper("reference", 1)
    defect = float(printed.balance_error[-1]) / float(printed.input_work[-1].sum())
    assert abs(defect) > 1e-3
    model = paper("reference", 1, "model", 2.0)
    assert abs(float(model.balance_error[-1])) < 1e-12


def test_paper_scheme_cosine_update_clips_and_keeps_the_branch():
    """Pairs 1 and 4 drift downward (ω̂ < 0): the phase continues below 0 instead of
    folding back into [0, π]."""
    r = pb.simulate(REF, 12.0, solver="paper", n_save=25)
    phase = np.asarray(r.phase)
    assert phase[-1, 0] < -0.5 and phase[-1, 3] < -0.5
    assert phase[-1, 1] > 0.5 and phase[-1, 2] > 0.5
    e_hat = np.asarray(r.difference_energy)
    assert np.all(e_hat >= 0)


def test_paper_cosine_update_tends_to_the_zero_width_limit():
    """The printed cosine update with clipping is the zero-phase-width limit of the model: as K
    grows, the pinned phases stop the collisions (docs/model.md, "The zero-width limit")."""
    works = [_total(pb.simulate(REF, 12.0, solver=pb.PaperScheme(refinement=k, rates="model", phase_drift=1.0), n_save=2))
             for k in (64, 4096)]
    assert abs(works[0] - _total(reference_solution("reference"))) < 5e-3 * works[0]
    assert works[1] < 1e-6


def test_paper_scheme_stops_when_a_step_drives_an_energy_negative():
    stiff = REF.replace(contact_stiffness=1e6)  # measured: step 4 takes E[3] to -0.29 J
    with pytest.raises(pb.SolveError, match=r"took E\[\d\] to .*increase refinement"):
        pb.simulate(stiff, 12.0, solver="paper", n_save=2)


@pytest.mark.parametrize("method", ["dopri5", "bosh3", pytest.param("kvaerno5", marks=pytest.mark.slow)])  # kvaerno5: 19 s of its own
def test_adaptive_solvers_by_name_agree(method):
    exact = _total(reference_solution("reference"))
    r = pb.simulate(REF, 12.0, solver=method, rtol=1e-8, atol=1e-11, n_save=2)
    assert abs(_total(r) - exact) / exact < 1e-5
    assert r.steps > 0 and r.status == 0


def test_default_solver_accuracy():
    exact = _total(reference_solution("reference"))
    r = pb.simulate(REF, 12.0, n_save=2)
    assert r.solver == "auto" == pb.DEFAULT_SOLVER
    assert r.stiff_steps == 0 and r.switches == 0  # the reference is not stiff: Tsit5 all the way
    assert abs(_total(r) - exact) / exact < 1e-6


@pytest.mark.slow  # over 12 s on 2 cores: the default suite stays within 5 minutes
def test_failed_solve_raises_with_reason_and_place():
    with pytest.raises(pb.SolveError, match=r"maximum number of solver steps.*max_steps = 5\)"):
        pb.simulate(REF, 12.0, solver="tsit5", max_steps=5, n_save=2)
    with pytest.raises(pb.SolveError, match=r"auto stopped at t = 0 s, before t1 = 12 s: The minimum step size.*before 12 s"):
        pb.simulate(REF, 12.0, rtol=1e-14, atol=1e-16, dtmin=1e-3, n_save=2)
    with pytest.raises(pb.SolveError, match="max_steps = 3"):
        pb.simulate(REF, 12.0, solver="paper", max_steps=3, n_save=2)


def test_bad_solver_arguments():
    with pytest.raises(ValueError, match="solver: unknown 'rk4'"):
        pb.simulate(REF, 1.0, solver="rk4")
    with pytest.raises(ValueError, match="rtol"):
        pb.simulate(REF, 1.0, rtol=-1.0)
    with pytest.raises(ValueError, match="refinement"):
        pb.simulate(REF, 1.0, solver=pb.PaperScheme(refinement=0))
    with pytest.raises(ValueError, match="t1"):
        pb.simulate(REF, float("nan"))
    with pytest.raises(ValueError, match="energy0"):
        pb.simulate(REF, 1.0, energy0=-1.0)


@pytest.mark.slow  # 22 s (the paper scheme's own compile on the reference)
def test_both_return_the_same_result_type():
    a = pb.simulate(REF, 2.0, n_save=5)
    b = pb.simulate(REF, 2.0, solver="paper", n_save=5)
    assert type(a) is type(b) is pb.Result
    for field in ("ts", "energy", "phase", "difference_energy", "collision_work", "internal_work", "input_work"):
        assert np.shape(getattr(a, field)) == np.shape(getattr(b, field))
    np.testing.assert_array_equal(a.ts, b.ts)
    assert isinstance(b.steps, int) and b.status == 0


@pytest.mark.parametrize("method", ["DOP853", "RK45", "Radau", "BDF", "LSODA"])
def test_scipy_solve_ivp_contenders_agree_and_close_the_books(method):
    """solve_ivp on the same jitted right-hand side (jacfwd Jacobian for the implicit methods):
    it confirms the Dopri8 reference (Radau at rtol 1e-8: 3e-11 apart) and keeps the books."""
    exact = _total(reference_solution("reference"))
    r = pb.simulate(REF, 12.0, solver=f"scipy-{method}", rtol=1e-8, atol=1e-11, n_save=2)
    assert abs(_total(r) - exact) / exact < 1e-7
    assert abs(float(r.balance_error[-1])) < 1e-12
    assert r.rhs_evaluations > 100 and r.solver == f"scipy-{method}"


@pytest.mark.parametrize("method", ["BDF", "Adams"])
def test_cvode_contenders_agree_and_close_the_books(method):
    """SUNDIALS CVODE through scikit-sundae on the same right-hand side (exact Jacobian): it
    agrees with the Dopri8 reference and keeps the books."""
    pytest.importorskip("sksundae")
    exact = _total(reference_solution("reference"))
    r = pb.simulate(REF, 12.0, solver=f"cvode-{method}", rtol=1e-9, atol=1e-12, n_save=3)
    assert abs(_total(r) - exact) / exact < 1e-6
    assert abs(float(r.balance_error[-1])) < 1e-12
    assert r.rhs_evaluations > 100 and r.solver == f"cvode-{method}"
    np.testing.assert_allclose(r.ts, [0.0, 6.0, 12.0])


def test_cvode_reports_a_step_budget_it_cannot_keep():
    pytest.importorskip("sksundae")
    with pytest.raises(pb.SolveError, match="CVODE BDF stopped"):
        pb.simulate(REF, 12.0, solver="cvode-BDF", rtol=1e-9, atol=1e-12, n_save=2, max_steps=10)
    with pytest.raises(ValueError, match="solver: unknown 'cvode-bdf'"):
        pb.simulate(REF, 1.0, solver="cvode-bdf")


def test_the_method_table_is_diffraxs():
    """``solvers._methods`` names the adaptive methods without importing diffrax: its table
    holds every adaptive diffrax solver that takes one ODE term and no arguments, with the
    right explicitness and cost per step (counted from the tableaux, FSAL once), and the
    Rosenbrock methods' stages."""
    import inspect

    import diffrax

    from solvers._methods import TABLE
    from solvers.rosenbrock import AbstractRosenbrock, Rodas4, Rodas5P

    found = {}
    for name in dir(diffrax):
        cls = getattr(diffrax, name)
        if not (inspect.isclass(cls) and issubclass(cls, diffrax.AbstractAdaptiveSolver)) or name.startswith("Abstract"):
            continue
        if inspect.isabstract(cls):
            continue
        try:
            solver = cls()
        except TypeError:  # a wrapper that needs arguments
            continue
        if solver.term_structure is not diffrax.AbstractTerm:
            continue
        tableau = getattr(solver, "tableau", None)
        stages = 1 if tableau is None else len(tableau.c) + 1 - bool(getattr(tableau, "fsal", False))
        explicit = not isinstance(solver, diffrax.AbstractImplicitSolver)
        found[name.lower()] = (name, explicit, stages)
    found["rodas5p"] = ("Rodas5P", False, Rodas5P.tableau.stages)
    found["rodas4"] = ("Rodas4", False, Rodas4.tableau.stages)
    assert issubclass(Rodas5P, AbstractRosenbrock)
    assert TABLE == found
