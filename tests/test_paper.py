"""The claims of the paper's §5 (reading notes, "Numbers the paper reports"), on the four presets.

Exact claims are asserted to rounding; approximate ones to ±25%; rankings as rankings. A claim
the documented model does not reproduce is xfail(strict=True) with the measured value, and the
README's table says so. Physical claims use the model (adaptive solve); claims about the
printed scheme's steps use that scheme as printed (K = 1).
"""

import functools

import numpy as np
import pytest

import powerbalance as pb
from helpers import T1, adaptive, paper


def approx25(value, target):
    return abs(value - target) <= 0.25 * abs(target)


@functools.lru_cache(maxsize=None)
def measures(name):
    r = adaptive(name)
    t = np.asarray(r.ts)
    e = np.asarray(r.energy)
    e_hat = np.asarray(r.difference_energy)
    s0 = np.asarray(r.model.threshold)
    above = e_hat > s0
    first = min(t[np.argmax(above[:, p])] for p in range(4) if above[:, p].any())
    wc = np.asarray(r.collision_work)
    wi = np.asarray(r.internal_work)
    collision_power = np.gradient(wc.sum(1), t)
    internal_power = np.gradient(wi.sum(1), t)
    t_r = np.asarray(r.model.pair_terms(r.energy[-1], r.phase[-1]).half_cycle_time)
    return dict(
        t=t, e=e, e_hat=e_hat, first=first, wc=wc, wi=wi, collision_power=collision_power,
        internal_power=internal_power, t_r=t_r, phase_sum=np.asarray(r.phase).sum(1),
        steps_20=20 * 12.0 / paper(name).steps,
    )


# -- §5.1 -------------------------------------------------------------------------------------
def test_5_1_natural_frequencies_near_half_hertz():
    f = np.sqrt(np.asarray(pb.preset("reference").stiffness)) / (2 * np.pi)
    assert round(f.min(), 3) == 0.503 and round(f.max(), 3) == 0.596


def test_5_1_initial_phase_about_0_3_rad():
    th0 = np.asarray(pb.PowerBalance(pb.preset("reference")).initial_state().phase)
    assert all(approx25(x, 0.3) for x in th0)


def test_5_1_threshold_of_collision_1():
    s0 = float(pb.PowerBalance(pb.preset("reference")).threshold[0])
    assert round(s0, 3) == 0.029 and abs(s0 - 0.028) < 0.0015  # 0.0292 J printed as 0.028 J


@pytest.mark.slow  # 14.5 s, a scheme compile of its own (the default run measured 5:33-5:43 in .ci/run with it)
@pytest.mark.xfail(strict=True, reason="measured: the printed scheme (K=1) takes 34 steps in 12 s, so 20 steps "
                   "cover 7.1 s, not about 12 s: contact shortens the half cycle to 0.31-0.36 s")
def test_5_1_twenty_steps_cover_about_12_s():
    assert approx25(measures("reference")["steps_20"], 12.0)


def test_5_1_first_collision_after_about_3_s():
    assert approx25(measures("reference")["first"], 3.0)  # measured 2.93 s (pairs 1 and 4)


def test_5_1_internal_work_rate_drops_once_collisions_begin():
    m = measures("reference")
    t, p = m["t"], m["internal_power"]
    peak = t[np.argmax(p)]
    assert approx25(peak, 3.5)  # measured: the rate peaks at about 4 s
    assert p[-1] < p.max()


@pytest.mark.xfail(strict=True, reason="measured: two collision cycles after the first collision (4.2 s) the "
                   "collision power is 0.032 W, 48% of its final 0.067 W; it settles after about 6 s")
def test_5_1_steady_after_about_two_collisions():
    m = measures("reference")
    t_two = m["first"] + 2 * 2 * m["t_r"].mean()
    i = np.searchsorted(m["t"], t_two)
    assert approx25(m["collision_power"][i], m["collision_power"][-1])


def test_5_1_outer_pairs_and_outer_oscillators_most_energetic():
    m = measures("reference")
    e_hat, e = m["e_hat"][-1], m["e"][-1]
    assert set(np.argsort(e_hat)[-2:]) == {0, 3}
    assert set(np.argsort(e)[-2:]) == {0, 4}
    assert set(np.argsort(m["wc"][-1])[-2:]) == {0, 3}  # Fig. 9: the same trend in the work


def test_5_1_input_equals_dissipation_and_work_grows_linearly():
    r = adaptive("reference")
    assert abs(float(r.balance_error[-1])) < 1e-12
    wc = np.asarray(r.collision_work).sum(1)
    t = np.asarray(r.ts)
    i8, i10 = np.searchsorted(t, 8.0), np.searchsorted(t, 10.0)
    assert approx25((wc[-1] - wc[i10]) / (wc[i10] - wc[i8]), 1.0)  # measured 0.96


@pytest.mark.xfail(strict=True, reason="measured: min over pairs of E/Ê at 12 s is 0.69; the outer pairs "
                   "settle near θ̂ ≈ 1.9 rad where Ê exceeds the oscillator energies")
def test_5_1_oscillator_energy_at_least_twice_difference_energy():
    m = measures("reference")
    e, e_hat = m["e"][-1], m["e_hat"][-1]
    assert min(min(e[p], e[p + 1]) / e_hat[p] for p in range(4)) >= 2.0


@pytest.mark.xfail(strict=True, reason="measured: internal work 0.740 J, collision work 0.556 J, ratio 1.33, "
                   "not about 2")
def test_5_1_internal_work_exceeds_collision_work_about_twice():
    m = measures("reference")
    assert approx25(m["wi"][-1].sum() / m["wc"][-1].sum(), 2.0)


@pytest.mark.xfail(strict=True, reason="measured: the sum of the phases goes from 1.35 rad to -0.66 rad "
                   "(pairs 1 and 4 drift down, 2 and 3 up, at different rates)")
def test_5_1_sum_of_phases_almost_constant():
    s = measures("reference")["phase_sum"]
    assert np.ptp(s) < 0.25 * abs(s[0])


# -- §5.2 -------------------------------------------------------------------------------------
@pytest.mark.xfail(strict=True, reason="measured: the printed scheme takes 50 steps in 12 s with a 0.01 m gap "
                   "(20 steps in 4.8 s, not about 7 s); the rate rises 1.47 times, not 2")
def test_5_2_twenty_steps_take_about_7_s():
    assert approx25(measures("narrow_gap")["steps_20"], 7.0)
    assert approx25(measures("reference")["steps_20"] / measures("narrow_gap")["steps_20"], 2.0)


@pytest.mark.xfail(strict=True, reason="measured: total collision work falls from 0.556 J to 0.479 J (ratio "
                   "0.86), not by about half")
def test_5_2_collision_work_falls_by_about_half():
    ratio = measures("narrow_gap")["wc"][-1].sum() / measures("reference")["wc"][-1].sum()
    assert approx25(ratio, 0.5)


def test_5_2_collision_work_falls():
    assert measures("narrow_gap")["wc"][-1].sum() < measures("reference")["wc"][-1].sum()


# -- §5.3 -------------------------------------------------------------------------------------
def test_5_3_twenty_steps_take_about_12_s_again():
    assert approx25(measures("soft_contact")["steps_20"], 12.0)  # measured 9.2 s
    assert measures("soft_contact")["steps_20"] > measures("narrow_gap")["steps_20"]


def test_5_3_collision_work_rises_and_oscillator_work_falls_slightly():
    soft, narrow = measures("soft_contact"), measures("narrow_gap")
    assert soft["wc"][-1].sum() > narrow["wc"][-1].sum()  # 0.560 J against 0.479 J
    fall = 1 - soft["wi"][-1].sum() / narrow["wi"][-1].sum()
    assert 0 < fall < 0.25  # measured 8.6%


# -- §5.4 -------------------------------------------------------------------------------------
@pytest.mark.xfail(strict=True, reason="measured: with eta_c = 0.1 the collision work is 0.325 J against "
                   "0.560 J with eta_c = 1 (42% lower): the restitution of eq. (43) rises with the lower loss "
                   "factor and D = T(1 - eps^2) falls")
def test_5_4_low_contact_damping_close_to_5_3():
    low, soft = measures("low_contact_damping"), measures("soft_contact")
    assert abs(low["wc"][-1].sum() / soft["wc"][-1].sum() - 1) < 0.1
    assert abs(low["wi"][-1].sum() / soft["wi"][-1].sum() - 1) < 0.1


def test_scheme_object_is_the_named_scheme_with_its_options():
    """``solver="paper"`` is ``pb.PaperScheme()`` with its defaults; the object carries the
    scheme's options and refuses a bad one by name."""
    by_name = pb.simulate(pb.preset("reference"), T1, solver="paper", n_save=2)
    by_object = pb.simulate(pb.preset("reference"), T1, solver=pb.PaperScheme(refinement=1, phase_drift=2.0), n_save=2)
    np.testing.assert_array_equal(np.asarray(by_object.collision_work), np.asarray(by_name.collision_work))
    assert by_name.solver == by_object.solver == "paper(K=1, rates=printed, drift=2, phase=cosine)"
    with pytest.raises(ValueError, match="rates: expected"):
        pb.PaperScheme(rates="exact")


@pytest.mark.parametrize("keyword, value, where", [
    ("refinement", 2, r"the scheme object, pb\.PaperScheme\(refinement=\.\.\.\)"),
    ("rates", "model", r"the scheme object, pb\.PaperScheme\(rates=\.\.\.\)"),
    ("phase_update", "phase", r"the scheme object, pb\.PaperScheme\(phase_update=\.\.\.\)"),
    ("phase_drift", 1.0, r"the model object, pb\.PaperModel\(phase_drift=\.\.\.\), for the adaptive solvers, or on the "
                         r"scheme object, pb\.PaperScheme\(phase_drift=\.\.\.\), for the paper scheme"),
    ("regularisation", pb.Regularisation(), r"the model object, pb\.PaperModel\(regularisation=\.\.\.\)"),
])
def test_a_former_keyword_of_simulate_says_where_it_now_goes(keyword, value, where):
    """``regularisation``, ``phase_drift`` (the model's) and ``refinement``, ``rates``,
    ``phase_update`` (the scheme's) are no longer keywords of ``simulate``: each is refused before
    anything is solved, in one line naming it and the object that takes it."""
    with pytest.raises(TypeError, match=rf"^simulate\(\) got '{keyword}': give it on {where}$"):
        pb.simulate(pb.preset("reference"), T1, solver="paper", **{keyword: value})
