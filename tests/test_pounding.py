"""Pounding probability and separation (docs/model.md § 13): the contact-free relative motion
against closed forms, Der Kiureghian's correlation against the Lyapunov covariance, the limits
(identical neighbours never pound, more gap less pounding), the root found where it should be,
bad input refused by name, and the probability against the direct simulation."""

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import powerbalance as pb
from powerbalance._cli import main
from powerbalance._excitation import _response
from powerbalance._relations._crossing import der_kiureghian_correlation, first_passage_hazard, upcrossing_rate

REF = pb.preset("reference")


@pytest.mark.parametrize("w1, w2, z1, z2", [(3.0, 3.5, 0.05, 0.05), (3.16, 3.74, 0.05, 0.02), (2.0, 6.0, 0.1, 0.03), (3.0, 3.0, 0.05, 0.05)])
def test_der_kiureghian_is_the_lyapunov_correlation_of_two_oscillators(w1, w2, z1, z2):
    """Two oscillators on one base under ideal white noise: their displacement correlation from
    A C + C Aᵀ + B Bᵀ = 0 is Der Kiureghian's closed form, to 1e-8."""
    a = np.zeros((4, 4))
    for k, (w, z) in enumerate(((w1, z1), (w2, z2))):
        a[2 * k, 2 * k + 1] = 1.0
        a[2 * k + 1, 2 * k] = -(w**2)
        a[2 * k + 1, 2 * k + 1] = -2 * z * w
    b = np.array([[0.0], [-1.0], [0.0], [-1.0]])
    c = scipy.linalg.solve_continuous_lyapunov(a, -b @ b.T)
    rho = c[0, 2] / np.sqrt(c[0, 0] * c[2, 2])
    assert abs(float(der_kiureghian_correlation(w1, w2, z1, z2)) - rho) < 1e-8


@pytest.mark.slow  # 5-11 s on 2 cores: the default suite stays within 5 minutes
def test_long_time_moments_are_the_stationary_spectral_integrals():
    """Far from the start the contact-free moments are ∫G|H|²df (displacement), ∫Gω²|H|²df
    (velocity) and ∫G Re(HᵣH̄ₛ)df (neighbours, no wave delay), by SciPy's quad, to 1e-8."""
    scene = REF.replace(wave_speed=1e12)
    m = _response.relative_motion(scene, np.linspace(0.0, 400.0, 801))
    omega = np.sqrt(np.asarray(scene.stiffness))
    zeta = 0.05
    h = lambda f, w: 1.0 / (w**2 - (2 * np.pi * f) ** 2 + 2j * zeta * w * 2 * np.pi * f)
    quad = lambda g, w: scipy.integrate.quad(g, 0.0, 5.0, points=sorted({float(x) / (2 * np.pi) for x in w}), limit=400,
                                             epsabs=0, epsrel=1e-12)[0]
    for r in range(scene.n):
        var = quad(lambda f: 0.1 * abs(h(f, omega[r])) ** 2, [omega[r]])
        vvar = quad(lambda f: 0.1 * (2 * np.pi * f) ** 2 * abs(h(f, omega[r])) ** 2, [omega[r]])
        assert abs(float(m.displacement_variance[-1, r]) / var - 1) < 1e-8
        assert abs(float(m.velocity_variance[-1, r]) / vvar - 1) < 1e-8
    for r in range(scene.n - 1):
        w = omega[r : r + 2]
        cross = quad(lambda f: 0.1 * (h(f, w[0]) * np.conj(h(f, w[1]))).real, w)
        rel = quad(lambda f: 0.1 * abs(h(f, w[0]) - h(f, w[1])) ** 2, w)
        var = np.asarray(m.displacement_variance[-1, r : r + 2])
        assert abs(float(m.correlation[-1, r]) - cross / np.sqrt(var[0] * var[1])) < 1e-8
        assert abs(float(m.relative_variance[-1, r]) / rel - 1) < 1e-8


def test_exact_steps_equal_the_closed_form():
    """Evenly spaced times are stepped (Y ← ΦY + A⁻¹(Φ − I)b), others use the closed form
    A⁻¹(e^{At} − I)b: the same moments to round-off."""
    ts = np.linspace(0.0, 20.0, 81)
    stepped = _response.relative_motion(REF, ts)
    closed = _response.relative_motion(REF, np.concatenate([ts[:-1], [ts[-1] * (1 + 1e-15)]]))  # not evenly spaced
    for field in ("relative_variance", "relative_velocity_variance", "relative_displacement_velocity", "displacement_variance"):
        a, b = np.asarray(getattr(stepped, field))[:-1], np.asarray(getattr(closed, field))[:-1]
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b)), field


def test_unrolled_hold_steps_are_the_steps_one_by_one():
    """One saved interval of k first-order-hold steps written as one sum, Φᵏy + Σᵢ cᵢeᵢ
    (``_hold_sum``), is the k steps y ← Φy + g₀e₀ + g₁(e₁ − e₀) taken one by one, to round-off;
    and ``computed_once`` returns its input bitwise."""
    from powerbalance._fusion import computed_once

    scene = pb.preset("kanai_tajimi").replace(envelope=pb.RiseHoldDecay(rise=2.0, hold=4.0, decay=3.0))
    k, h, t0 = 7, 0.125 / 7, 1.3

    @jax.jit  # one compiled program, not one per operation
    def both(scene, key):
        _, w, _, a, mu1, mu2, b = _response._setup(scene, jnp.zeros(scene.n))
        e = scene.envelope(t0 + h * jnp.arange(k + 1))
        y0 = jax.random.normal(key, b.shape) + 1j * jax.random.normal(jax.random.fold_in(key, 1), b.shape)
        phi, g0, g1 = _response._hold_step(a, mu1, mu2, b, h)
        y = y0
        for i in range(k):
            y = _response._matvec(phi, y) + g0 * e[i] + g1 * (e[i + 1] - e[i])
        power, c = _response._hold_sum(a, mu1, mu2, b, h, k)
        return y, _response._matvec(power, y0) + sum(c[i] * e[i] for i in range(k + 1)), w

    y, unrolled, w = both(scene, jax.random.key(3))
    assert float(jnp.max(jnp.abs(unrolled - y))) <= 1e-12 * float(jnp.max(jnp.abs(y)))
    x = jnp.exp(-1j * w * 0.37) * (1 + 1e-3j)
    assert np.array_equal(np.asarray(computed_once(x)), np.asarray(x))


def test_delayed_states_are_the_states_stepped_at_that_delay():
    """Under a modulated envelope the states of an oscillator whose base is delayed by τ = m·dt
    (``delayed_state``: the undelayed states τ later, moved by whole saved intervals) are those
    stepped with the delay from rest (``amplitudes`` with per-base delays), to round-off; the
    first saved state is rest itself."""
    scene = pb.preset("kanai_tajimi").replace(envelope=pb.RiseHoldDecay(rise=2.0, hold=4.0, decay=3.0))
    ts = np.linspace(0.0, 8.0, 65)
    dt = ts[1] - ts[0]
    delays = jnp.asarray([0.0, 3 * dt, 0.0, 7 * dt, 0.0])

    @jax.jit  # one compiled program
    def both(scene):
        w, _, states, system = _response.undelayed_states(scene, ts)
        moved = [_response.delayed_state(scene, states, system, c, delays[c]) for c in (1, 3)]
        _, _, disp, vel = _response.amplitudes(scene, ts, delays)
        return states[0], [m[..., 0] for m in moved], [m[..., 1] + 1j * w[None, :] * m[..., 0] for m in moved], disp, vel

    rest, disp_moved, vel_moved, disp, vel = both(scene)
    assert not np.any(np.asarray(rest))
    for c, d, v in zip((1, 3), disp_moved, vel_moved):
        assert float(jnp.max(jnp.abs(d - disp[:, :, c]))) <= 1e-12 * float(jnp.max(jnp.abs(disp[:, :, c])))
        assert float(jnp.max(jnp.abs(v - vel[:, :, c]))) <= 1e-12 * float(jnp.max(jnp.abs(vel[:, :, c])))


@pytest.mark.slow  # 5-11 s on 2 cores: the default suite stays within 5 minutes
def test_envelope_steps_converge_at_second_order(monkeypatch):
    """A modulated scene's moments with the envelope linear over steps of h: halving h divides
    the change by about four (first-order hold, exact oscillator)."""
    quake = pb.preset("kanai_tajimi").replace(envelope=pb.RiseHoldDecay(rise=2.0, hold=4.0, decay=3.0))
    ts = np.linspace(0.0, 12.0, 25)
    runs = []
    for step in (0.1, 0.05, 0.025):
        monkeypatch.setattr(_response, "ENVELOPE_STEP", step)
        runs.append(np.asarray(_response.relative_motion(quake, ts).relative_variance))
    d1, d2 = np.max(np.abs(runs[0] - runs[1])), np.max(np.abs(runs[1] - runs[2]))
    assert 3.0 < d1 / d2 < 5.0, d1 / d2


def test_stationary_upcrossing_rate_is_rices():
    rate = upcrossing_rate(0.3, 0.04, 0.5)
    assert abs(float(rate) - np.sqrt(0.5 / 0.04) / (2 * np.pi) * np.exp(-0.3**2 / (2 * 0.04))) < 1e-15


def test_vanmarcke_tends_to_poisson_for_broad_band_motion_at_high_levels():
    """q = 1 (λ₁ = 0) and a high level: the clumping correction vanishes."""
    args = (6.0, 1.0, 2.0, 0.0, 0.0)
    ratio = float(first_passage_hazard(*args, rule="vanmarcke") / first_passage_hazard(*args, rule="poisson"))
    assert abs(ratio - 1.0) < 1e-6


def test_vanmarcke_hazard_has_a_finite_derivative_where_its_bandwidth_is_clipped():
    """Early in a build-up λ₁² can exceed λ₀λ₂ by rounding, q² is clipped to 0 and q^1.2's
    derivative there was 0·∞ (a NaN slope for the integral rule's searches): now finite, and
    the hazard's derivative in the level is the central difference's."""
    import jax

    hazard = jax.jit(lambda v: first_passage_hazard(v[0], v[1], v[2], v[3], v[4]))
    tangent = jax.jit(lambda v, dv: jax.jvp(hazard, (v,), (dv,))[1])
    clipped = jnp.asarray([0.5, 1.0, 9.0, 0.2, 3.0000001])  # level, λ₀, λ₂, E[xẋ], λ₁ with λ₁² > λ₀λ₂
    assert np.isfinite(float(tangent(clipped, jnp.ones(5))))
    v, level = jnp.asarray([0.5, 1.0, 9.0, 0.2, 2.0]), jnp.asarray([1.0, 0, 0, 0, 0])
    slope = float(tangent(v, level))
    central = (float(hazard(v + 1e-6 * level)) - float(hazard(v - 1e-6 * level))) / 2e-6
    assert abs(slope - central) < 1e-6 * abs(slope)


def test_secant_search_falls_back_to_the_whole_range_from_a_poor_start():
    """The integral rule's root (Newton from a hazard rule's root and slope, then secant steps):
    two evaluations from a good start and slope, three from a start 3 % off, four from a slope
    2× off or of the wrong size; from a start far off, the Illinois search over the whole range after at
    most four (14 more); every way the root of e = −log(x/x*) − (x/x* − 1)/2, x = level²
    (monotone, nearly linear near the root, as the integral rule's excess)."""
    import jax
    from powerbalance._analysis._pounding import _search

    calls = []
    root = 0.3

    def excess(level):
        jax.debug.callback(lambda: calls.append(1))
        v = level**2 / root**2
        return -jnp.log(v) - 0.5 * (v - 1.0)

    hi = jnp.asarray([10.0])
    slope = -1.5 / root**2
    search = jax.jit(lambda guess, s: _search(excess, hi, guess, s))
    for guess, s, most in [(0.301, slope, 2), (0.31, slope, 3), (0.29, 0.5 * slope, 4), (0.29, 2 * slope, 4),
                           (0.31, -1e6, 4), (3.0, slope, 4 + 14), (0.01, slope, 4 + 14)]:
        calls.clear()
        got = float(search(jnp.asarray([guess]), jnp.asarray([s]))[0])
        assert abs(got - root) < 1e-6 * root, (guess, s, got)
        assert len(calls) <= most, (guess, s, len(calls))


# The integral rule's tests use 6 s (T = 49 on its grid: its joint rates per level, about T²/4,
# are the cost); the hazard rules' 30 s.
T1 = {"integral": 6.0, "vanmarcke": 30.0}


def test_panels_of_zero_width_are_counted_and_left_out():
    """The reference row's integral-rule quadrature has 56 panels (57 edges: 8 resonance edges
    of each of 5 oscillators, 17 of the uniform grid). 19 have zero width: buildings 4 and 5 are
    buildings 1 and 2 again (7 coinciding edges each within the band), and every building's
    lowest edge ω(1 − 64ζ) < 0 is clipped onto the band's 0. With PANELS the nodes and weights
    are those of the other 37, bitwise, in order, then zero-weight ones up to PANELS."""
    from powerbalance._analysis import _pounding

    bare = _pounding._bare(REF)
    q = _pounding._quadrature("integral")
    assert int(_response.panel_count(bare, q)) == 37 and _pounding._panels(bare, "integral") == 40
    omega, zeta = _response._frequencies(bare)
    w, weights = (np.asarray(x).reshape(56, 8) for x in _response._nodes(bare, omega, zeta, q))
    kept = w[:, -1] > w[:, 0]
    assert kept.sum() == 37 and np.all(weights[~kept] == 0)
    cw, cweights = (np.asarray(x).reshape(40, 8) for x in _response._nodes(bare, omega, zeta, _pounding._quadrature("integral", 40)))
    assert np.array_equal(cw[:37], w[kept]) and np.array_equal(cweights[:37], weights[kept]) and np.all(cweights[37:] == 0)


@pytest.mark.slow  # 8-17 s on 2 cores, two programs each; the default run keeps the nodes' test above
@pytest.mark.parametrize("rule", ["integral", "vanmarcke"])
def test_the_probability_without_the_zero_width_panels_is_the_whole_quadratures(rule):
    """What the public functions compute on the panels that carry weight equals the sums over
    every panel but for the order of their terms (measured: 6e-16 integral, 8e-14 Vanmarcke, whose
    small probabilities are a difference)."""
    from powerbalance._analysis import _pounding

    bare = _pounding._bare(REF)
    every = np.asarray(_pounding._probability(bare, 6.0, rule)[0])
    np.testing.assert_allclose(pb.pounding_probability(REF, 6.0, rule=rule).probability, every, rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("rule", pb.FIRST_PASSAGE_RULES)
def test_identical_neighbours_without_wave_delay_never_pound(rule):
    same = REF.replace(stiffness=12.0, wave_speed=1e12)
    p = pb.pounding_probability(same, 6.0, rule=rule)
    assert np.all(p.probability == 0.0) and np.all(p.mean_contacts == 0.0)


@pytest.mark.parametrize("rule", ["integral", "vanmarcke"])
def test_probability_falls_as_the_gap_grows(rule):
    from powerbalance._analysis._pounding import probability_against_gap

    gaps = np.linspace(0.01, 0.6, 8)
    p = probability_against_gap(REF, T1[rule], gaps, rule=rule)
    assert np.all(np.diff(p, axis=0) <= 1e-12) and p[0].min() > 0.9 and p[-1].max() < 0.05


# Vanmarcke's: 9.8 s (the default run measured 5:49–6:09 on a clean clone, over its 5 minutes); the default rule's stays there
@pytest.mark.parametrize("rule, tolerance", [("integral", 2e-6), pytest.param("vanmarcke", 1e-6, marks=pytest.mark.slow)])
def test_separation_puts_the_target_probability_at_the_required_gap(rule, tolerance):
    """The root: 12 Illinois iterations over the whole range (hazard rules); a Newton step from
    the Vanmarcke root with its slope and one or two secant steps (integral; measured within
    4.6e-7 of P here, 7e-10 at 30 s; 1e-5 was the tolerance of the bracketed search before it)."""
    t1 = T1[rule]
    sep = pb.separation(REF, t1, 0.2, rule=rule)
    for r, gap in enumerate(sep.required_gap):
        gaps = np.array(REF.gap, float)
        gaps[r] = gap
        assert abs(pb.pounding_probability(REF.replace(gap=gaps.tolist()), t1, rule=rule).final[r] - 0.2) < tolerance
    assert np.all(sep.abs_rule >= sep.srss_rule) and np.all(sep.srss_rule >= sep.double_difference_rule - 1e-12)
    assert np.all(np.abs(sep.correlation) <= 1)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: pb.separation(REF, 30.0, 1.5), "probability: must be in (0, 1), got 1.5"),
        (lambda: pb.separation(REF, 30.0, 0.0), "probability: must be in (0, 1), got 0.0"),
        (lambda: pb.pounding_probability(REF, 0.0), "t1: must be > 0 and finite, got 0.0"),
        (lambda: pb.pounding_probability(REF, -3), "t1: must be > 0 and finite, got -3"),
        (lambda: pb.pounding_probability(REF, 10.0, rule="gumbel"), "rule: expected one of integral, madsen_krenk, vanmarcke, poisson, got 'gumbel'"),
        (lambda: pb.pounding_probability(REF.replace(loss_factor=[0.1, 0, 0.1, 0.1, 0.1]), 10.0), "loss_factor"),
        (lambda: pb.separation(REF, 10.0, 0.1, rule="gumbel"), "rule: expected one of integral, madsen_krenk, vanmarcke, poisson, got 'gumbel'"),
        (lambda: pb.separation(REF, 10.0, 0.1, wrt="contact_stiffness"), "wrt: 'contact_stiffness' is not a field the pounding statistics can be differentiated in"),
        (lambda: pb.separation(REF, 10.0, 0.1, wrt=[]), "wrt: expected a field name or a list of them, got []"),
        (lambda: pb.separation(REF, 10.0, 0.1, wrt=("mass", "mass")), "wrt: a field named twice"),
        (lambda: pb.pounding_probability(REF, 10.0, wrt="band"), "wrt: 'band' is not a field the pounding statistics can be differentiated in"),
    ],
)
def test_bad_input_is_refused_by_name(call, message):
    with pytest.raises((ValueError, TypeError)) as caught:
        call()
    assert message in str(caught.value)


@pytest.mark.slow  # 5-11 s on 2 cores: the default suite stays within 5 minutes
def test_separation_cli_json(capsys):
    assert main(["separation", "--t1", "30", "--probability", "0.2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["probability"] == 0.2 and len(out["required_gap"]) == 4 and len(out["probability_at_gap"]) == 4
    assert set(out) >= {"abs", "srss", "double_difference", "correlation", "peak", "mean_contacts_at_gap"}


@pytest.mark.slow
def test_separation_cli_prints_the_derivatives(capsys):
    args = ["separation", "--preset", "kanai_tajimi", "--t1", "20", "--rule", "vanmarcke", "--wrt", "psd", "stiffness"]
    assert main(args + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    d = out["derivatives"]
    assert set(d) == {"psd", "stiffness"} and np.shape(d["psd"]) == (4,) and np.shape(d["stiffness"]) == (4, 5)
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "d(required gap)/d(psd)" in text and "stiffness[5]" in text


@functools.lru_cache(maxsize=None)
def _isolated_reference(r, gap):
    """The reference row with only pair r able to touch (the other gaps 100 m), and the fraction
    of 2000 direct realisations with a contact by 60 s (one ensemble for both rules)."""
    gaps = [100.0] * 4
    gaps[r] = gap
    scene = REF.replace(gap=gaps)
    direct = pb.simulate_direct(scene, 60.0, 2000, progress=False)
    return scene, float(np.mean(np.asarray(direct.contacts.onsets)[:, r] >= 1))


@pytest.mark.slow
@pytest.mark.parametrize("r, gap", [(0, 0.25), (1, 0.3), (2, 0.3)])
@pytest.mark.parametrize("rule", ["integral", "vanmarcke"])
def test_the_probability_is_the_direct_fraction_on_an_isolated_pair(r, gap, rule):
    """Only pair r can touch: the direct fraction against both rules, within 0.03."""
    scene, fraction = _isolated_reference(r, gap)
    p = float(pb.pounding_probability(scene, 60.0, rule=rule).final[r])
    assert abs(p - fraction) < 0.03, (p, fraction)


@pytest.mark.slow
def test_the_integral_rule_holds_where_vanmarcke_clumps_too_much():
    """Row 1000 (neighbours of 3.34 and 2.71 rad/s: a relative motion that beats), pair 1-2
    alone able to touch at 0.282 m: 2000 Gaussian direct realisations of 60 s give 0.514 with a
    contact (benchmarks/results/pounding_gaussian.json); the integral equation within 0.03 of the
    fraction, Vanmarcke's hazard 0.14 under it (measured: 0.522 and 0.372; 0.530 with Rice's
    joint rate alone as the integral equation's kernel)."""
    scene = pb.validation_scene(1000).replace(gap=[0.282, 3.6])
    direct = pb.simulate_direct(scene, 60.0, 2000, progress=False, amplitudes="gaussian")
    fraction = float(np.mean(np.asarray(direct.contacts.onsets)[:, 0] >= 1))
    integral = float(pb.pounding_probability(scene, 60.0).final[0])
    vanmarcke = float(pb.pounding_probability(scene, 60.0, rule="vanmarcke").final[0])
    assert abs(integral - fraction) < 0.03, (integral, fraction)
    assert fraction - vanmarcke > 0.1, (vanmarcke, fraction)


@pytest.mark.slow
def test_gap_tradeoff_is_the_sweep_and_the_probability_side_by_side(tmp_path):
    gaps = [0.05, 0.15, 0.3]
    ds = pb.gap_tradeoff(REF, 6.0, gaps, model="paper", progress=False)
    assert ds["collision_work"].shape == (3, 4) and ds["probability"].shape == (3, 4)
    for k, g in enumerate(gaps):
        one = pb.simulate(REF.replace(gap=g), 6.0, n_save=2)
        np.testing.assert_allclose(ds["collision_work"].values[k], np.asarray(one.collision_work[-1]), rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(ds["probability"].values[k], pb.pounding_probability(REF.replace(gap=g), 6.0).final, rtol=1e-12)
    assert np.all(np.diff(ds["probability"].values, axis=0) <= 0)
    path = tmp_path / "tradeoff.png"
    pb.plot_gap_tradeoff(ds, path)
    assert path.stat().st_size > 10_000


@pytest.mark.slow  # the modulated separation's own compile (about 12 s)
@pytest.mark.parametrize("rule", ["integral", "vanmarcke"])
def test_separation_under_a_modulated_envelope_puts_the_target_at_the_required_gap(rule):
    """Under a rise-hold-decay envelope the delay across a pair is a shift in time of the
    undelayed states: each pair's required gap, set as that pair's gap alone, gives the target
    probability by the stepped moments of pounding_probability (measured: within 1.7e-6 with
    Vanmarcke's rule; the two ways differ at second order in the envelope's sub-step)."""
    scene = pb.preset("kanai_tajimi").replace(envelope=pb.RiseHoldDecay(2.0, 8.0, 6.0))
    sep = pb.separation(scene, 20.0, 0.2, rule=rule)
    for r in range(scene.n - 1):
        gaps = np.asarray(scene.gap, float).copy()
        gaps[r] = sep.required_gap[r]
        p = pb.pounding_probability(scene.replace(gap=gaps.tolist()), 20.0, rule=rule).final[r]
        assert abs(p - 0.2) < 1e-5, p


def _probability_gradient(scene, rule, t1=8.0, rel=1e-5):
    """The reverse-mode derivative in the second oscillator's stiffness of the summed probability of
    every pair by t1 under ``rule``, and its central, right and left differences (step ``rel`` of k)."""
    from powerbalance._analysis import _pounding

    stiff = jnp.asarray(scene.stiffness)
    f = jax.jit(lambda k: jnp.sum(_pounding._probability(scene.replace(stiffness=k), t1, rule)[0][-1]))
    grad = float(jax.grad(f)(stiff)[1])
    h = rel * float(stiff[1])
    e = jnp.zeros_like(stiff).at[1].set(h)
    f0, up, down = float(f(stiff)), float(f(stiff + e)), float(f(stiff - e))
    return grad, (up - down) / (2 * h), (up - f0) / h, (f0 - down) / h


@pytest.mark.slow  # two rules, each its program and its gradient's
@pytest.mark.parametrize("rule", ["integral", "vanmarcke"])
def test_probability_gradient_in_a_stiffness_is_the_central_difference(rule):
    """Under a modulated envelope the probability's reverse-mode derivative in a stiffness equals
    its central difference (converged to 1e-8 from 1e-4 to 1e-7 of k). It was NaN: Rice's rate
    at rest took 0·∞ in its discarded branch, and the integral rule's √weight of a zero-width
    panel had an infinite derivative. Measured: 4e-7 (integral), 3.4e-5 (Vanmarcke)."""
    scene = pb.preset("kanai_tajimi").replace(gap=0.15, envelope=pb.RiseHoldDecay(rise=2.0, hold=4.0, decay=3.0))
    grad, central, _, _ = _probability_gradient(scene, rule)
    assert np.isfinite(grad) and abs(grad - central) <= 1e-4 * abs(central), (grad, central)


KANAI_TAJIMI = pb.preset("kanai_tajimi").replace(gap=0.15)
# the same row with buildings 4 and 5 moved 1.3 % off buildings 1 and 2: no building repeated, so
# no two quadrature breakpoints coincide and the statistics are differentiable
DISTINCT = KANAI_TAJIMI.replace(stiffness=np.asarray(KANAI_TAJIMI.stiffness) * np.array([1, 1, 1, 1.013, 0.987]))


@pytest.mark.slow
@pytest.mark.parametrize("rule", ["integral", "vanmarcke"])
def test_probability_gradient_is_the_central_difference_where_no_buildings_repeat(rule):
    """Under a stationary envelope, on the Kanai-Tajimi row with no building repeated
    (``DISTINCT``): the reverse-mode derivative is the central difference. Measured at 1e-6 of k:
    8e-11 (integral), 9e-10 (Vanmarcke)."""
    grad, central, _, _ = _probability_gradient(DISTINCT, rule, rel=1e-6)
    assert abs(grad - central) <= 1e-6 * abs(central), (grad, central)


@pytest.mark.slow
@pytest.mark.parametrize("rule, kink", [("integral", 5.35e-4), ("vanmarcke", 9.3e-3)])
def test_probability_has_a_kink_where_two_buildings_repeat(rule, kink):
    """On the preset (buildings 1, 2, 3, 1, 2) two buildings' quadrature breakpoints coincide,
    and moving one of them opens a panel on one side or the other of the other's: the probability
    has two one-sided slopes, ``kink`` apart (relative; measured at 1e-6 of k: 5.354e-4 integral,
    6.26e-4 before its kernel was qualified, 9.26e-3 Vanmarcke), and the reverse-mode derivative is one of them (the left one: within
    1.7e-6 and 1.2e-5, the one-sided differences' own O(h)). The central difference is their mean,
    which the old strict xfail took for an error of the derivative (3.1e-4 and 4.6e-3 off it)."""
    grad, central, right, left = _probability_gradient(KANAI_TAJIMI, rule, rel=1e-6)
    assert abs(left - grad) <= 3e-5 * abs(grad), (grad, left)
    assert abs((right - left) / grad - kink) <= 0.05 * kink, (right, left, grad)
    assert abs((central - grad) / grad - kink / 2) <= 0.05 * kink, (central, grad)  # what the old xfail measured


@pytest.mark.slow
@pytest.mark.parametrize("rule", ["integral", "vanmarcke"])
def test_probability_derivatives_are_the_central_differences(rule):
    """``pounding_probability(..., wrt=...)``: dPᵣ(t1)/d(field) against central differences of the
    probabilities (steps of 1e-6 of each value) on the row with no building repeated, a pair's
    own gap (level and delay) and a stiffness."""
    p = pb.pounding_probability(DISTINCT, 8.0, rule=rule, wrt=("gap", "stiffness"))
    assert p.derivatives["gap"].shape == (4, 4) and p.derivatives["stiffness"].shape == (4, 5)
    for field, j in (("gap", 1), ("stiffness", 3)):
        value = np.asarray(getattr(DISTINCT, field), float)
        e = np.where(np.arange(value.size) == j, 1e-6 * value, 0.0)
        up = pb.pounding_probability(DISTINCT.replace(**{field: value + e}), 8.0, rule=rule).final
        down = pb.pounding_probability(DISTINCT.replace(**{field: value - e}), 8.0, rule=rule).final
        central = (up - down) / (2 * e[j])
        ad = p.derivatives[field][:, j]
        assert np.max(np.abs(ad - central)) <= 1e-5 * np.max(np.abs(central)), (field, ad, central)
    assert p.derivatives["gap"][1, 1] < 0  # more gap, less pounding


def test_a_two_building_required_gap_grows_as_the_square_root_of_the_input_level():
    """The default run's test of the derivatives: two buildings, 4 s, Poisson's rule (the smallest
    programs), no wave delay (1e12 m/s), so d(gap)/dG₀ = gap/(2G₀) exactly."""
    scene = pb.Scene(mass=[1.0, 1.0], stiffness=[10.0, 14.0], loss_factor=0.1, gap=0.1, contact_stiffness=1e3,
                     contact_loss_factor=0.2, psd=0.02, band=[0.0, 5.0], wave_speed=1e12)
    sep = pb.separation(scene, 4.0, 0.2, rule="poisson", wrt=("psd", "stiffness"))
    np.testing.assert_allclose(sep.derivatives["psd"], sep.required_gap / (2 * float(scene.psd)), rtol=1e-10)
    assert sep.derivatives["stiffness"].shape == (1, 2) and np.all(np.isfinite(sep.derivatives["stiffness"]))


def test_the_command_line_offers_every_differentiable_field_and_rule():
    from powerbalance._cli import _parser

    sub = next(a for a in _parser()._actions if a.dest == "command").choices["separation"]
    wrt = next(a for a in sub._actions if a.dest == "wrt")
    assert tuple(wrt.choices) == pb.SEPARATION_PARAMETERS
    rule = next(a for a in sub._actions if a.dest == "rule")
    assert tuple(rule.choices) == pb.FIRST_PASSAGE_RULES and rule.default == pb.FIRST_PASSAGE_RULES[0]


@pytest.mark.slow  # two programs (the search's, the gradient's): the default run stays within its 5 minutes
def test_required_gap_grows_as_the_square_root_of_the_input_level():
    """Without the wave's delay (a speed of 1e12 m/s) the motion scales as √G₀ and the required
    gap with it, so d(gap)/dG₀ = gap/(2G₀) exactly: measured within 4e-13 (Vanmarcke's rule, its
    program the smallest; the integral rule's derivatives are checked against central differences)."""
    scene = KANAI_TAJIMI.replace(wave_speed=1e12)
    sep = pb.separation(scene, 20.0, 0.1, rule="vanmarcke", wrt="psd")
    np.testing.assert_allclose(sep.derivatives["psd"], sep.required_gap / (2 * float(scene.psd)), rtol=1e-10)
    assert set(sep.to_dict()["derivatives"]) == {"psd"}


def _central_required(scene, field, j, rule, t1=20.0, rel=1e-3):
    value = np.asarray(getattr(scene, field), float)
    e = np.zeros_like(value)
    e[...] = rel * value
    if value.ndim:
        e = np.where(np.arange(value.size) == j, e, 0.0)
    up = pb.separation(scene.replace(**{field: value + e}), t1, 0.1, rule=rule).required_gap
    down = pb.separation(scene.replace(**{field: value - e}), t1, 0.1, rule=rule).required_gap
    return (up - down) / (2 * float(np.max(e)))


@pytest.mark.slow  # the gradient programs of both rules
@pytest.mark.parametrize("rule, tolerance", [("integral", 5e-4), ("vanmarcke", 2e-4)])
def test_required_gap_derivatives_are_the_central_differences(rule, tolerance):
    """d(required gap)/d(field) by the implicit function theorem against central differences of
    the required gaps themselves (steps of 1e-3 of each value): stiffnesses, the wave speed and
    G₀ on the row with no building repeated (the other gaps' are 0 under a stationary envelope:
    only a pair's own gap delays its neighbour). ``tolerance`` is relative to the largest entry;
    measured: 1.0e-4 (integral) and 6e-5 (Vanmarcke), both the central differences' own error:
    a root settled to about 1e-6 of itself, divided by a step of 1e-3."""
    sep = pb.separation(DISTINCT, 20.0, 0.1, rule=rule, wrt=("stiffness", "wave_speed", "psd", "gap"))
    d = sep.derivatives
    assert d["stiffness"].shape == (4, 5) and d["wave_speed"].shape == (4,) and d["gap"].shape == (4, 4)
    for field, j, ad in (("stiffness", 1, d["stiffness"][:, 1]), ("stiffness", 3, d["stiffness"][:, 3]),
                         ("wave_speed", None, d["wave_speed"]), ("psd", None, d["psd"])):
        central = _central_required(DISTINCT, field, j, rule)
        assert np.max(np.abs(ad - central)) <= tolerance * np.max(np.abs(central)), (field, j, ad, central)
    assert np.max(np.abs(d["gap"])) < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("rule", ["integral", "vanmarcke"])
def test_under_a_modulated_envelope_the_first_gap_moves_every_later_required_gap(rule):
    """Under a rise-hold-decay envelope (rise 2 s, hold 4 s, decay 3 s) and a slow wave (2 m/s),
    at t1 = 5 s, within the strong motion, the first gap delays every later arrival and so
    shortens the later pairs' shaking by t1. Measured against central differences with steps of
    1e-3 of the gap: 2.4e-5 (integral) and 4e-5 (Vanmarcke) of the largest entry. Vanmarcke's
    required gaps are not smooth in the arrival time there (docs/model.md § 13.4: with steps of
    1e-2 one pair's central difference jumps to +0.041 against -1.2e-4), so the steps stay small;
    its pair 4-5 even grows (+0.0088), where the integral rule's every later pair shrinks."""
    scene = DISTINCT.replace(envelope=pb.RiseHoldDecay(rise=2.0, hold=4.0, decay=3.0), wave_speed=2.0)
    ad = pb.separation(scene, 5.0, 0.1, rule=rule, wrt="gap").derivatives["gap"]
    central = _central_required(scene, "gap", 0, rule, t1=5.0)
    assert ad[0, 0] == 0.0 and np.max(np.abs(ad[1:, 0])) > 5e-3
    assert rule != "integral" or np.all(ad[1:, 0] < 0)
    assert np.max(np.abs(ad[:, 0] - central)) <= 2e-4 * np.max(np.abs(central)), (ad[:, 0], central)


# The gaps of benchmarks/results/pounding_gaussian_8000.json (8000 Gaussian direct realisations,
# every 95 % interval within ±0.011) where Rice's joint rate alone (rule "madsen_krenk") misses
# the direct fraction by more than 0.03: (scene, pair, gap).
_MADSEN_KRENK_MISSES = [("kanai_tajimi rise-hold-decay", 1, 0.13), ("kanai_tajimi rise-hold-decay", 4, 0.13),
                        ("row 1001", 2, 0.278), ("row 1002", 3, 0.237), ("row 1003", 1, 0.24), ("row 1003", 1, 0.30),
                        ("row 1003", 2, 0.26), ("row 1005", 2, 0.071)]


@pytest.mark.slow  # eight 60 s isolated pairs under two rules
def test_the_qualified_kernel_meets_the_direct_fractions_where_rices_joint_rate_misses():
    """On the eight stored gaps where the unqualified kernel misses the 8000-realisation direct
    fraction by more than 0.03 (0.031-0.044), the default kernel is within 0.03 (measured: all
    within 0.022; docs/model.md § 13.2)."""
    import os
    from benchmarks.pounding import FAR, _isolated, _scale, scenes

    with open(os.path.join(os.path.dirname(__file__), "..", "benchmarks", "results", "pounding_gaussian_8000.json")) as f:
        stored = {e["name"]: e for e in json.load(f)["scenes"]}
    known = {name: (scene, t1) for name, scene, t1 in scenes(6)}
    for name, pair, gap in _MADSEN_KRENK_MISSES:
        entry = next(x for x in stored[name]["isolated"] if x["pair"] == pair and abs(x["gap"] - gap) < 2e-3)
        scene, t1 = known[name]
        isolated = _isolated(scene, pair - 1, entry["gap"], FAR * float(np.max(_scale(scene, t1))))
        plain = float(pb.pounding_probability(isolated, t1, rule="madsen_krenk").final[pair - 1])
        qualified = float(pb.pounding_probability(isolated, t1).final[pair - 1])
        assert abs(plain - entry["direct"]) > 0.03, (name, pair, plain, entry["direct"])
        assert abs(qualified - entry["direct"]) <= 0.03, (name, pair, qualified, entry["direct"])


@pytest.mark.slow  # the separation's and the gradient's programs at 40 s
def test_required_gap_derivatives_are_finite_where_a_modulated_motion_has_decayed():
    """The modulated Kanai-Tajimi row of the benchmarks (rise 2 s, hold 8 s, decay 6 s, 40 s): its
    middle pairs' motion has decayed to 1/29 of the gap by 34 s, where the qualified kernel's
    share of qualified crossings is 1e-154; the ratio N/share had a derivative that overflowed
    (d(excess)/d(gap) NaN on pairs 2 and 3) until such times take ν₂ (``_SHARE_FLOOR``)."""
    scene = pb.preset("kanai_tajimi").replace(envelope=pb.RiseHoldDecay(rise=2.0, hold=8.0, decay=6.0))
    sep = pb.separation(scene, 40.0, 0.1, wrt=("stiffness",))
    d = sep.derivatives["stiffness"]
    assert d.shape == (4, 5) and np.all(np.isfinite(d)) and np.all(np.isfinite(sep.required_gap))
