"""The direct time-history simulator: books, linear response, a free impact, the ground motion.

Each module-level fixture runs (and compiles) once; the whole file takes about half a minute on
two cores.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import powerbalance as pb
from powerbalance._direct import (
    DirectModel,
    contact_damping_ratio,
    dashpot_contact_time,
    dashpot_restitution,
    default_time_step,
    mean_and_ci,
    simulate_direct,
)
from powerbalance._direct._ground_motion import (
    arrival_delays,
    band_amplitudes,
    record_length,
    sample_base_motion,
    sample_ground_motion,
)
from solvers.newmark import kinetic_energy, solve_newmark

NARROW = pb.preset("narrow_gap")
CASES = [(law, disp, "split") for law in ("no_tension", "viscoelastic_gap") for disp in ("relative", "absolute")]
CASES += [("no_tension", "absolute", "newmark")]


# -- the books -----------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=CASES, ids=lambda c: "-".join(c))
def ensemble(request):
    law, disp, integrator = request.param
    return simulate_direct(NARROW, 6.0, realizations=3, contact_law=law, displacements=disp, progress=False,
                           integrator=integrator)


def test_books_close_for_every_realisation(ensemble):
    """W_in + W_ci = ΔE + W_int + W_c to 1e-13 of the input, realisation by realisation, with
    collisions in every pair; the Newmark iterations converged to round-off."""
    r = ensemble
    n, T = NARROW.n, r.ts.shape[0]
    assert r.displacement.shape == r.velocity.shape == r.energy.shape == (3, T, n)
    assert r.collision_work.shape == r.contact_input_work.shape == r.contacts.onsets.shape == (3, n - 1)
    assert r.input_work.shape == r.internal_work.shape == (3, n)
    assert float(r.ts[-1]) == pytest.approx(6.0, abs=1e-12) and r.dt <= default_time_step(NARROW)
    assert np.all(np.asarray(r.contacts.onsets) > 0)
    assert np.all(np.asarray(r.collision_work) > 0)
    assert np.all(np.abs(np.asarray(r.relative_books_defect)) <= 1e-13), r.relative_books_defect
    if r.integrator == "newmark":
        assert np.all(np.asarray(r.residual) <= 1e-12 * np.asarray(r.force_scale))
    if r.displacements == "relative":
        assert np.all(np.asarray(r.contact_input_work) == 0.0)
    else:  # the bases do work through the contacts; the books need it
        assert np.any(np.abs(np.asarray(r.contact_input_work)) > 1e-6)


def test_integrator_books_kinetic_energy_to_round_off():
    """solve_newmark alone: ½Mv² changes by the booked work of all components, for a force
    with a kink (a one-sided spring) and a sampled drive."""
    mass = jnp.array([1.0, 3.0])
    steps = 400
    drive = jnp.sin(0.05 * jnp.arange(steps + 1))[:, None] * jnp.array([1.0, -0.5])

    def forces(u, v, t, d):
        return {"spring": -jnp.array([4.0, 9.0]) * u, "stop": -50.0 * jnp.maximum(u - 0.01, 0.0), "drive": d}

    sol = solve_newmark(forces, mass, jnp.zeros(2), jnp.array([0.3, 0.0]), 0.02, steps, drive=drive, save_every=8)
    change = kinetic_energy(mass, sol.v[-1]) - kinetic_energy(mass, sol.v[0])
    booked = sum(sol.work.values())
    assert sol.ts.shape == (51,) and sol.u.shape == (51, 2)
    assert float(jnp.max(sol.u[:, 0])) > 0.01  # the stop was hit
    np.testing.assert_allclose(change, booked, rtol=0, atol=1e-14)
    assert float(sol.residual) <= 1e-13 * float(sol.force_scale)


# -- no contacts: the linear oscillator ----------------------------------------------------------
APART = pb.Scene(
    mass=[1.0, 1.5],
    stiffness=[(2 * math.pi) ** 2, 1.5 * (2 * math.pi * 1.2) ** 2],
    loss_factor=0.2,
    gap=1e3,  # never closes
    contact_stiffness=100.0,
    contact_loss_factor=1.0,
    psd=0.1,
    band=[0.0, 5.0],
    wave_speed=1e4,  # a delay of 0.1 s, as on the reference (a longer one only costs FFT length)
)


@pytest.fixture(scope="module")
def apart():
    return simulate_direct(APART, 20.0, realizations=300, seed=3, progress=False)


def _band_limited_energy(m, k, eta, psd, f_hi):
    """E of a viscously damped oscillator (c = ηk/ω) under the band-limited white base
    acceleration, ∫₀^f_hi G ½m(Ω² + ω²)|H(Ω)|² df, by quadrature."""
    omega = math.sqrt(k / m)
    f = np.linspace(0.0, f_hi, 400001)
    w = 2 * np.pi * f
    h2 = 1 / ((omega**2 - w**2) ** 2 + (eta * omega * w) ** 2)
    return np.trapezoid(psd * 0.5 * m * (w**2 + omega**2) * h2, f)


def test_no_contact_mean_energy_is_input_power_over_loss(apart):
    """Out of contact the ensemble-mean energy, time-averaged over t > 5/(ηω), is the linear
    response to the band-limited spectrum within the Monte-Carlo 95 % interval (≈ 3 %), and
    P/(ηω) = (mG/4)/(ηω) (eqs. 2, 3a; white noise) within that interval plus the 1.6 % that the
    band edge at 5 Hz removes from the velocity's tail."""
    r = apart
    assert np.all(np.asarray(r.contacts.onsets) == 0) and np.all(np.asarray(r.collision_work) == 0)
    m, k = np.asarray(APART.mass), np.asarray(APART.stiffness)
    omega = np.sqrt(k / m)
    model = m * 0.1 / 4 / (0.2 * omega)
    band = np.array([_band_limited_energy(m[i], k[i], 0.2, 0.1, 5.0) for i in range(2)])
    assert np.all((band < model) & (band > 0.98 * model))
    late = np.asarray(r.ts) > 5 / (0.2 * omega.min())
    per_realisation = np.asarray(r.energy)[:, late].mean(axis=1)
    mean, ci = mean_and_ci(per_realisation)
    assert np.all(ci < 0.04 * model)
    assert np.all(np.abs(mean - band) < ci), (mean, band, ci)
    assert np.all(np.abs(mean - model) < ci + 0.02 * model), (mean, model, ci)


def test_sinusoidal_base_gives_the_transfer_function():
    """A base acceleration A cos Ωt: after the transient, u = A|H| cos(Ωt − φ) with
    |H| = 1/√((ω² − Ω²)² + (ηωΩ)²), tan φ = ηωΩ/(ω² − Ω²) (viscous c = ηk/ω), to 1e-3."""
    scene = APART.replace(mass=1.0, stiffness=(2 * math.pi) ** 2)
    omega, big_omega, amplitude = 2 * math.pi, 0.7 * 2 * math.pi, 0.5
    dt, steps = 1.0 / 200, 8000  # 40 s, 200 steps per natural period
    t = dt * jnp.arange(steps + 1)
    accel = amplitude * jnp.cos(big_omega * t)[:, None] * jnp.ones(2)
    model = DirectModel(scene, jnp.asarray(dt))
    sol, _ = eqx.filter_jit(lambda m, d: m.solve(d, steps))(model, {"acceleration": accel})
    tail = t > 30.0
    basis = np.stack([np.cos(big_omega * t[tail]), np.sin(big_omega * t[tail])], axis=1)
    (a, b), *_ = np.linalg.lstsq(basis, np.asarray(sol.u[tail, 0]), rcond=None)
    gain = amplitude / math.hypot(omega**2 - big_omega**2, 0.2 * omega * big_omega)
    phase = math.atan2(0.2 * omega * big_omega, omega**2 - big_omega**2)
    assert math.hypot(a, b) == pytest.approx(gain, rel=1e-3)
    assert math.atan2(b, a) == pytest.approx(phase - math.pi, abs=1e-3)  # u = −A|H|cos(Ωt − φ)


# -- a free impact -------------------------------------------------------------------------------
FREE = pb.Scene(
    mass=1.0,
    stiffness=1e-12,
    loss_factor=0.0,
    gap=0.1,
    contact_stiffness=100.0,
    contact_loss_factor=1.0,
    psd=0.0,
    band=[0.0, 0.0],
    wave_speed=1.0,
    n=2,
)


@pytest.mark.parametrize("law", ["no_tension", "viscoelastic_gap"])
def test_free_impact_restitution_and_loss(law):
    """Two free masses, one moving at 1 m/s: one contact; −δ̇_out/δ̇_in and its duration equal
    the dashpot's closed forms to 1e-3 (dt = 1/4000 of the contact period), and the collision
    work equals the energy lost."""
    omega = math.sqrt(100.0 / 0.5)
    period = 2 * math.pi / omega
    r = simulate_direct(
        FREE, 0.1 + 0.6 * period, realizations=1, dt=period / 4000, contact_law=law, save_every=1,
        initial_velocity=[1.0, 0.0], progress=False,
    )
    zeta = contact_damping_ratio(FREE)
    assert int(r.contacts.onsets[0, 0]) == 1 and int(r.contacts.completed[0, 0]) == 1
    assert float(r.mean_restitution[0, 0]) == pytest.approx(float(dashpot_restitution(zeta, law)[0]), rel=1e-3)
    assert float(r.mean_duration[0, 0]) == pytest.approx(float(dashpot_contact_time(zeta, omega, law)[0]), rel=1e-3)
    assert float(r.mean_impact_energy[0, 0]) == pytest.approx(0.5 * 0.5 * 1.0**2, rel=1e-9)
    lost = float(jnp.sum(r.energy[0, 0] - r.energy[0, -1]))
    assert float(r.collision_work[0, 0]) == pytest.approx(lost, rel=1e-12)


def test_no_tension_restitution_exceeds_the_uncut_one():
    """The cut stops the dashpot pulling the masses back together, so ε is larger with it."""
    zeta = jnp.array([0.1, 0.5, 0.9])
    assert np.all(dashpot_restitution(zeta, "no_tension") > dashpot_restitution(zeta, "viscoelastic_gap"))
    assert float(dashpot_restitution(0.0)) == 1.0


# -- the ground motion ---------------------------------------------------------------------------
REFERENCE = pb.preset("reference")


@pytest.fixture(scope="module")
def motion():
    dt, steps = 0.01, 3000
    length = record_length(steps, dt, float(arrival_delays(REFERENCE)[-1]))
    draws = [sample_ground_motion(REFERENCE, dt, steps, 0, i, length) for i in range(20)]
    return dt, length, jax.tree.map(lambda *x: np.stack(x), *draws)


def test_ground_motion_variance_is_spectrum_times_band(motion):
    """Var a = G(f_hi − f_lo): exactly in the amplitudes, to 3 % over 20 records of 30 s."""
    dt, length, g = motion
    amplitude = band_amplitudes(REFERENCE.psd, REFERENCE.band, length, dt)
    assert float(jnp.sum(amplitude**2) / 2) == pytest.approx(0.1 * 5.0, rel=1e-12)
    assert float(jnp.var(g.acceleration)) == pytest.approx(0.5, rel=0.03)
    assert length * dt >= 2 * 30.0


def test_ground_motion_is_delayed_by_gap_over_wave_speed(motion):
    """Base r+1 repeats base r Δ/c = 0.1 s later (10 samples): exactly, and as the peak of the
    cross-correlation."""
    dt, _, g = motion
    a = np.asarray(g.acceleration)
    for r in range(REFERENCE.n - 1):
        np.testing.assert_allclose(a[:, 10:, r + 1], a[:, :-10, r], rtol=0, atol=1e-12)
    lags = np.arange(-25, 26)
    cc = [np.mean(a[:, 30 + k : -30 + k, 1] * a[:, 30:-30, 0]) for k in lags]
    assert lags[int(np.argmax(cc))] * dt == pytest.approx(0.1, abs=1e-12)


def test_ground_motion_velocity_and_displacement_integrate_the_acceleration(motion):
    """v and x are the antiderivatives of the same sum: the trapezoidal rule between samples
    agrees to O((2πf dt)²) (below 1 % at dt = 0.01 s, f ≤ 5 Hz)."""
    dt, _, g = motion
    a, v, x = (np.asarray(q) for q in (g.acceleration, g.velocity, g.displacement))
    dv, trap_a = v[:, 1:] - v[:, :-1], 0.5 * dt * (a[:, 1:] + a[:, :-1])
    dx, trap_v = x[:, 1:] - x[:, :-1], 0.5 * dt * (v[:, 1:] + v[:, :-1])
    assert np.max(np.abs(dv - trap_a)) < 0.01 * np.max(np.abs(dv))
    assert np.max(np.abs(dx - trap_v)) < 1e-3 * np.max(np.abs(dx))


def test_base_offsets_are_the_differences_of_the_base_motions():
    """The offsets the absolute contact sees, x_g,r − x_g,r₊₁ with their rate and acceleration,
    are the differences of neighbouring bases' displacement, velocity and acceleration."""
    dt, steps = 0.01, 1000
    length = record_length(steps, dt, float(arrival_delays(REFERENCE)[-1]))
    g = sample_ground_motion(REFERENCE, dt, steps, 0, 5, length)
    acc, offset = sample_base_motion(REFERENCE, dt, steps, 0, [5], length, absolute=True)
    np.testing.assert_allclose(acc[0, :, : steps + 1].T, g.acceleration, rtol=0, atol=1e-14)
    for k, series in enumerate((g.displacement, g.velocity, g.acceleration)):
        x = np.asarray(series)
        np.testing.assert_allclose(offset[0, k, :, : steps + 1].T, x[:, :-1] - x[:, 1:], rtol=0, atol=1e-12 * np.max(np.abs(x)))


@pytest.mark.parametrize("displacements", ["relative", "absolute"])
def test_split_step_follows_the_implicit_newmark_step(displacements):
    """The same realisation integrated by both integrators at a quarter of the default step:
    displacements within 1e-3 of the largest over 10 s of pounding (measured 4.7e-5 relative and
    3.7e-5 absolute on this realisation), collision work per pair within 1 %."""
    scene = pb.preset("narrow_gap")
    kw = dict(realizations=1, seed=2, dt=default_time_step(scene) / 4, contact_law="viscoelastic_gap",
              displacements=displacements, save_every=1, progress=False)
    split = simulate_direct(scene, 10.0, **kw)
    newmark = simulate_direct(scene, 10.0, integrator="newmark", **kw)
    u_s, u_n = np.asarray(split.displacement), np.asarray(newmark.displacement)
    assert np.max(np.abs(u_s - u_n)) < 1e-3 * np.max(np.abs(u_n))
    assert np.all(np.asarray(newmark.collision_work) > 0)
    np.testing.assert_allclose(split.collision_work, newmark.collision_work, rtol=1e-2)


def test_one_compiled_loop_for_every_ensemble():
    """The compiled loop is typed on array kinds only: ensembles of other sizes, rows, contact
    laws, displacements, records and histories all run the one program compiled first."""
    from powerbalance._direct._kernel import integrate

    simulate_direct(NARROW, 0.5, realizations=2, progress=False)
    simulate_direct(NARROW, 0.5, realizations=9, displacements="absolute", history=True, progress=False)
    simulate_direct(APART, 0.5, realizations=1, contact_law="viscoelastic_gap", initial_velocity=[0.1, 0.0], progress=False)
    simulate_direct(pb.preset("el_centro"), 0.5, progress=False)
    assert len(integrate.signatures) == 1, integrate.signatures


def test_realisations_do_not_depend_on_the_batch():
    """Realisation i is drawn from its own key: the same in a batch of 1 as in a batch of 3."""
    a = simulate_direct(NARROW, 0.5, realizations=3, batch=3, progress=False)
    b = simulate_direct(NARROW, 0.5, realizations=3, batch=1, progress=False)
    np.testing.assert_array_equal(np.asarray(a.displacement), np.asarray(b.displacement))


# -- validation ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"realizations": 0}, "realizations"),
        ({"realizations": 2.5}, "realizations"),
        ({"realizations": True}, "realizations"),
        ({"t1": 0.0}, "t1"),
        ({"t1": -1.0}, "t1"),
        ({"t1": math.inf}, "t1"),
        ({"t1": math.nan}, "t1"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.01}, "dt"),
        ({"contact_law": "hertz"}, "contact_law"),
        ({"displacements": "total"}, "displacements"),
        ({"save_every": 0}, "save_every"),
        ({"batch": 0}, "batch"),
        ({"iterations": 0}, "iterations"),
        ({"integrator": "verlet"}, "integrator"),
        ({"initial_velocity": [1.0, 2.0]}, "initial_velocity"),
    ],
)
def test_invalid_inputs_name_the_parameter(kwargs, name):
    args = {"t1": 1.0, "realizations": 1, "progress": False} | kwargs
    with pytest.raises(ValueError, match=rf"^{name}: .*{kwargs[name]!r}" if name != "initial_velocity" else name):
        simulate_direct(NARROW, **args)
