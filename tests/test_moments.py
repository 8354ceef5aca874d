"""The second-moment model: its contact-free limit, its books, its band storage against a dense
implementation, the free-impact restitution, smoothness, vmap and gradients."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.optimize
import scipy.stats

import powerbalance as pb
from powerbalance._relations._contact import contact_damping_ratio, kelvin_voigt_restitution
from powerbalance._direct import dashpot_restitution
from powerbalance._models._moments import MomentBalance, MomentState, flip, stationary_covariance
from powerbalance._scene import anonymous
from solvers import final_state_adaptive

from helpers import PRESETS


def _row(n=3, **over):
    values = dict(mass=[1.0, 1.6, 0.7][:n] if n <= 3 else 1.0, stiffness=[10.0, 14.0, 8.0][:n] if n <= 3 else 12.0,
                  loss_factor=[0.1, 0.06, 0.15][:n] if n <= 3 else 0.1, gap=0.05, contact_stiffness=300.0,
                  contact_loss_factor=0.8, psd=0.1, band=[0.0, 5.0], wave_speed=2.0, name="row", n=n)
    values.update(over)
    return pb.Scene(**values)


@functools.lru_cache(maxsize=None)
def _moments(name: str, t1: float = 12.0) -> pb.Result:
    return pb.simulate(pb.preset(name), t1, model="moments", n_save=61)


def _dense(cov_band: np.ndarray, b: int) -> np.ndarray:
    """The (2n × 2n) matrix of a band, filled from both halves."""
    d, n = cov_band.shape[:2]
    out = np.zeros((2 * n, 2 * n))
    for k in range(-b, b + 1):
        for r in range(n):
            s = r + k
            if 0 <= s < n:
                out[2 * r:2 * r + 2, 2 * s:2 * s + 2] = cov_band[b + k, r]
    return out


# -- the contact-free limit ----------------------------------------------------------------------
def _quad_covariance(scene: pb.Scene) -> np.ndarray:
    """C_lin by scipy's adaptive quadrature of the same frequency integral (independent nodes)."""
    m, k, eta = (np.asarray(getattr(scene, f)) for f in ("mass", "stiffness", "loss_factor"))
    omega = np.sqrt(k / m)
    rate = eta * k / omega / m
    delay = np.concatenate([[0.0], np.cumsum(np.asarray(scene.gap))]) / float(scene.wave_speed)
    lo, hi = 2 * np.pi * np.asarray(scene.band)
    g = float(scene.psd)
    n = scene.n

    def h(w, r):
        base = -np.exp(-1j * w * delay[r]) / (omega[r] ** 2 - w**2 + 1j * w * rate[r])
        return np.array([base, 1j * w * base])

    out = np.zeros((2 * n, 2 * n))
    for r in range(n):
        for s in range(n):
            for i in range(2):
                for j in range(2):
                    f = lambda w: (h(w, r)[i] * np.conj(h(w, s)[j])).real * g / (2 * np.pi)  # noqa: E731
                    out[2 * r + i, 2 * s + j] = scipy.integrate.quad(
                        f, lo, hi, points=sorted(set(omega.tolist())), limit=400, epsabs=0, epsrel=1e-12)[0]
    return out


def test_stationary_covariance_matches_adaptive_quadrature():
    scene = _row(3)
    ours = _dense(np.asarray(stationary_covariance(anonymous(scene), 2)), 2)
    ref = _quad_covariance(scene)
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    assert np.max(np.abs(ours - ref) / scale) < 1e-8


def test_stationary_covariance_is_the_lyapunov_solution_of_white_noise():
    """Without delays (a wave of 10¹² m/s) and over a band far above the oscillators, C_lin plus
    the out-of-band tail (quad) is the Lyapunov solution of perfectly correlated white noise of
    intensity G/2: the closed form of the contact-free row."""
    scene = _row(3, wave_speed=1e12, band=[0.0, 40.0])
    m, k, eta = (np.asarray(getattr(scene, f)) for f in ("mass", "stiffness", "loss_factor"))
    omega = np.sqrt(k / m)
    a = np.zeros((6, 6))
    for r in range(3):
        a[2 * r, 2 * r + 1] = 1.0
        a[2 * r + 1, 2 * r] = -omega[r] ** 2
        a[2 * r + 1, 2 * r + 1] = -eta[r] * k[r] / omega[r] / m[r]
    e_v = np.zeros((6, 1))
    e_v[1::2] = -1.0
    lyap = scipy.linalg.solve_continuous_lyapunov(a, -(float(scene.psd) / 2) * e_v @ e_v.T)
    # The tail: quad up to 10³ Hz, beyond it |h_u̇|² = 1/ω² to 10⁻¹³ (G/(2π)/W on the u̇u̇ entries).
    tail = _quad_covariance(scene.replace(band=[40.0, 1e3]))
    tail[1::2, 1::2] += float(scene.psd) / (2 * np.pi) / (2 * np.pi * 1e3)
    ours = _dense(np.asarray(stationary_covariance(anonymous(scene), 2)), 2)
    scale = np.sqrt(np.outer(np.diag(lyap), np.diag(lyap)))
    assert np.max(np.abs(ours + tail - lyap) / scale) < 1e-8


def test_without_contacts_the_moments_settle_on_the_stationary_covariance():
    """Gaps of 10³ m (no impacts): the second moment reaches C_lin, to 1e-8 of its diagonal."""
    scene = _row(3, gap=1e3, loss_factor=0.3)
    result = pb.simulate(scene, 150.0, model="moments", rtol=1e-11, atol=1e-16, n_save=2)
    m = np.asarray(result.state.second_moment[-1])
    c = np.asarray(result.model.stationary)
    assert np.max(np.abs(m - c)) < 1e-8 * np.max(np.abs(c))
    assert np.max(np.abs(np.asarray(result.collision_work[-1]))) == 0.0


def test_input_power_is_the_exact_stationary_input():
    """cᵣ⟨u̇ᵣ²⟩ of the contact-free row, against the paper's mG/4 (eq. 3b, its white-noise limit):
    within 1 % on the reference, whose band ends well above every resonance."""
    model = MomentBalance(anonymous(pb.preset("reference")))
    p = np.asarray(model.input_power())
    np.testing.assert_allclose(p, 0.025, rtol=1e-2)
    assert np.all(p < 0.025)  # the band cuts the tail above 5 Hz


# -- the books ------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", PRESETS)
def test_books_close(name):
    r = _moments(name)
    scale = float(np.sum(np.asarray(r.input_work[-1])))
    assert np.max(np.abs(np.asarray(r.balance_error))) < 1e-13 * scale
    assert r.summary()["model"] == "moments"


# -- the band storage against a dense implementation ------------------------------------------------
def _dense_rate(model: MomentBalance, m_full: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same right-hand side written with dense matrices (2n × 2n), for checking the band."""
    s = model.scene
    n = s.n
    mass, k, eta = (np.asarray(getattr(s, f)) for f in ("mass", "stiffness", "loss_factor"))
    omega = np.sqrt(k / mass)
    c_d = eta * k / omega
    a = np.zeros((2 * n, 2 * n))
    for r in range(n):
        a[2 * r, 2 * r + 1] = 1.0
        a[2 * r + 1, 2 * r] = -omega[r] ** 2
        a[2 * r + 1, 2 * r + 1] = -c_d[r] / mass[r]
    c_lin = _dense(np.asarray(model.stationary), n - 1)
    q = -(a @ c_lin + c_lin @ a.T)
    dm = a @ m_full + m_full @ a.T + q
    dmu = a @ mu
    cov = m_full - np.outer(mu, mu)
    eps = np.asarray(model.restitution)
    gap = np.asarray(s.gap)
    loss = np.zeros(n - 1)
    for p in range(n - 1):
        e = np.zeros(2 * n)
        e[2 * p], e[2 * p + 2] = 1.0, -1.0
        ev = np.roll(e, 1)
        pm = np.stack([e, ev], 1)  # P = [e_x, e_ẋ]
        big_s = pm.T @ cov @ pm
        mean = pm.T @ mu
        m_i = mass[p] * mass[p + 1] / (mass[p] + mass[p + 1])
        lam = gap[p] - mean[0]
        mu_c = mean[1] + big_s[0, 1] / big_s[0, 0] * lam
        var_c = big_s[1, 1] - big_s[0, 1] ** 2 / big_s[0, 0]
        if model.closure == "gaussian":
            dens = np.exp(-0.5 * lam**2 / big_s[0, 0]) / np.sqrt(2 * np.pi * big_s[0, 0])
        else:
            dens = _truncated_density(lam, big_s[0, 0])
        vs = np.linspace(0, mu_c + 12 * np.sqrt(var_c), 200001)[1:]
        wv = np.exp(-0.5 * (vs - mu_c) ** 2 / var_c) / np.sqrt(2 * np.pi * var_c)
        integ = lambda f: scipy.integrate.trapezoid(f * wv, vs)  # noqa: E731
        i2, i3 = integ(vs**2), integ(vs**3)
        imp = m_i * (1 + eps[p])
        j1, jv, j2 = dens * imp * i2, dens * imp * (i3 - mean[1] * i2), dens * imp**2 * i3
        bvec = np.zeros(2 * n)
        bvec[2 * p + 1], bvec[2 * p + 3] = -1 / mass[p], 1 / mass[p + 1]
        y = j1 * mu + cov @ pm @ np.linalg.solve(big_s, np.array([j1 * lam, jv]))
        dm += np.outer(bvec, y) + np.outer(y, bvec) + j2 * np.outer(bvec, bvec)
        dmu += j1 * bvec
        loss[p] = dens * 0.5 * m_i * (1 - eps[p] ** 2) * i3
    return dm, dmu, loss


def _truncated_density(distance: float, variance: float) -> float:
    """Density at the gap of the Gaussian truncated there with the given mean distance below the
    gap and variance (scipy's truncnorm, α by brentq)."""
    sd = np.sqrt(variance)
    ratio = lambda a: (scipy.stats.truncnorm(-np.inf, a).mean() * -1 + a) / scipy.stats.truncnorm(-np.inf, a).std()  # noqa: E731
    target = distance / sd
    # below h(−8) (a mean within about a standard deviation of the gap) the model holds α = −8
    alpha = -8.0 if target <= ratio(-8.0) else scipy.optimize.brentq(lambda a: ratio(a) - target, -8.0, 39.0, xtol=1e-14)
    dist = scipy.stats.truncnorm(-np.inf, alpha)
    return dist.pdf(alpha - 1e-13) / (sd / dist.std())


def _random_state(model: MomentBalance, seed: int) -> tuple[MomentState, np.ndarray, np.ndarray]:
    """A positive-definite second moment of the size the presets reach, with a mean."""
    n, b = model.scene.n, model.bandwidth
    rng = np.random.default_rng(seed)
    c = _dense(np.asarray(model.stationary), b)
    root = np.linalg.cholesky(c + 1e-6 * np.eye(2 * n))
    mix = root @ (np.eye(2 * n) + 0.3 * rng.standard_normal((2 * n, 2 * n)))
    cov = mix @ mix.T
    mu = 0.2 * np.sqrt(np.diag(cov)) * rng.standard_normal(2 * n)
    m_full = cov + np.outer(mu, mu)
    band = np.zeros((2 * b + 1, n, 2, 2))
    for k in range(-b, b + 1):
        for r in range(n):
            if 0 <= r + k < n:
                band[b + k, r] = m_full[2 * r:2 * r + 2, 2 * (r + k):2 * (r + k) + 2]
    z = jnp.zeros
    state = MomentState(jnp.asarray(band), jnp.asarray(mu.reshape(n, 2)), z(n - 1), z(n), z(n))
    return state, m_full, mu


@pytest.mark.parametrize("n, closure", [(2, "gaussian"), (4, "gaussian"), (4, "truncated")])
def test_band_storage_matches_a_dense_implementation(n, closure):
    scene = pb.Scene(mass=np.linspace(0.8, 1.4, n), stiffness=np.linspace(9, 15, n), loss_factor=0.1, gap=0.03,
                     contact_stiffness=100.0, contact_loss_factor=1.0, psd=0.1, band=[0.0, 5.0], wave_speed=1.0)
    model = MomentBalance(scene, closure=closure)
    state, m_full, mu = _random_state(model, seed=n)
    rate = jax.jit(lambda y: model.vector_field(0.0, y))(state)  # compiled: op by op it took 8-9 s
    dm, dmu, loss = _dense_rate(model, m_full, mu)
    got = _dense(np.asarray(rate.second_moment), n - 1)
    scale = np.max(np.abs(dm))
    assert np.max(np.abs(got - dm)) < 1e-7 * scale  # the dense side integrates ⟨Vʲ⟩ by trapezoid
    np.testing.assert_allclose(np.asarray(rate.mean).ravel(), dmu, rtol=1e-7, atol=1e-9 * np.max(np.abs(dmu)))
    np.testing.assert_allclose(np.asarray(rate.collision_work), loss, rtol=1e-7)


def test_truncated_density_limits():
    """Far from the gap the cut Gaussian is the Gaussian; with its mean at the half-normal's
    distance, the density is the half-normal's 2φ(0)/s."""
    from powerbalance._models._moments import truncated_density

    assert float(truncated_density(jnp.asarray(6.0), jnp.asarray(1.0))) == pytest.approx(np.exp(-18) / np.sqrt(2 * np.pi), rel=1e-7)
    s = 0.7
    mean_distance, var = s * np.sqrt(2 / np.pi), s * s * (1 - 2 / np.pi)
    assert float(truncated_density(jnp.asarray(mean_distance), jnp.asarray(var))) == pytest.approx(2 / np.sqrt(2 * np.pi) / s, rel=1e-12)


def test_flip_is_the_transpose():
    model = MomentBalance(anonymous(_row(3)))
    state, m_full, _ = _random_state(model, seed=1)
    assert np.max(np.abs(_dense(np.asarray(flip(state.second_moment, 2)), 2) - m_full.T)) < 1e-15 * np.max(np.abs(m_full))


def test_a_narrower_band_is_a_truncation_of_the_full_covariance():
    """The band keeps |r − s| ≤ b: its stationary blocks are those of the full covariance."""
    scene = anonymous(pb.preset("reference"))
    full = np.asarray(stationary_covariance(scene, 4))
    band = np.asarray(stationary_covariance(scene, 2))
    np.testing.assert_allclose(band, full[2:7], rtol=1e-13, atol=1e-17)


# -- the free impact ------------------------------------------------------------------------------
def _integrated_restitution(zeta: float) -> float:
    f = lambda t, y: [y[1], -y[0] - 2 * zeta * y[1]]  # noqa: E731
    event = lambda t, y: y[0] + 2 * zeta * y[1]  # noqa: E731
    event.terminal, event.direction = True, -1
    sol = scipy.integrate.solve_ivp(f, [0, 100], [0.0, 1.0], events=event, rtol=1e-12, atol=1e-14)
    return -sol.y_events[0][0][1]


@pytest.mark.parametrize("zeta", [0.0, 0.1, 0.5, 0.95, 0.9995, 1.0, 1.0005, 1.5, 3.0, 10.0])
def test_kelvin_voigt_restitution_against_integration(zeta):
    expected = 1.0 if zeta == 0 else _integrated_restitution(zeta)
    assert float(kelvin_voigt_restitution(zeta)) == pytest.approx(expected, rel=2e-7)


def test_restitution_is_the_direct_simulators_below_critical_damping():
    zeta = contact_damping_ratio(pb.preset("reference"))
    np.testing.assert_allclose(kelvin_voigt_restitution(zeta), dashpot_restitution(zeta), rtol=1e-14)
    grad = jax.grad(lambda z: kelvin_voigt_restitution(z))(1.0)
    assert np.isfinite(float(grad)) and float(grad) < 0


# -- smooth, vmap-able, differentiable -------------------------------------------------------------
def test_the_jacobian_is_finite_at_rest_and_continuous():
    model = MomentBalance(anonymous(_row(3)))
    flat0, unravel = jax.flatten_util.ravel_pytree(model.initial_state())
    jac = jax.jit(jax.jacfwd(lambda f: jax.flatten_util.ravel_pytree(model.vector_field(0.0, unravel(f)))[0]))
    state, _, _ = _random_state(model, seed=3)
    flat, _ = jax.flatten_util.ravel_pytree(state)
    j_rest, j = np.asarray(jac(flat0)), np.asarray(jac(flat))
    assert np.all(np.isfinite(j_rest)) and np.all(np.isfinite(j))
    direction = np.random.default_rng(0).standard_normal(flat.shape) * np.abs(np.asarray(flat))
    changes = [np.max(np.abs(np.asarray(jac(flat + h * direction)) - j)) for h in (1e-3, 1e-4)]
    assert changes[1] < 0.2 * changes[0]  # Lipschitz: a tenth of the step, a tenth of the change


@pytest.mark.slow  # a Jacobian program each (10 s on 2 cores): the default suite stays within 5 minutes
@pytest.mark.parametrize("impact, crossing", [("restoring", "symmetric"), ("contact", "symmetric"), ("contact", "departing")])
def test_the_jacobian_is_finite_at_rest_with_each_impact_law(impact, crossing):
    """The speed-by-speed laws regress the springs' pull on (x, ẋ) through S⁻¹: with det S floored as
    the impacts' own regression is, their derivatives are finite at rest (M = 0) too."""
    model = MomentBalance(anonymous(_row(3)), impact=impact, crossing=crossing)
    flat0, unravel = jax.flatten_util.ravel_pytree(model.initial_state())
    jac = jax.jit(jax.jacfwd(lambda f: jax.flatten_util.ravel_pytree(model.vector_field(0.0, unravel(f)))[0]))
    state, _, _ = _random_state(model, seed=3)
    flat, _ = jax.flatten_util.ravel_pytree(state)
    assert np.all(np.isfinite(np.asarray(jac(flat0)))) and np.all(np.isfinite(np.asarray(jac(flat))))


def test_impact_and_crossing_travel_with_the_model_and_are_checked():
    """``MomentModel(crossing=..., impact=...)`` reaches the compiled solve's configuration and the
    bound model; an unknown value is refused by name, before anything is traced."""
    from powerbalance._analysis._program import bind, config_of

    spec = pb.MomentModel(impact="contact", crossing="departing")
    config = config_of(spec, 3, "tsit5", 1000)
    assert (config.impact, config.crossing) == ("contact", "departing")
    bound = bind(config, None, anonymous(_row(3)))
    assert (bound.impact, bound.crossing) == ("contact", "departing")
    with pytest.raises(ValueError, match="crossing: expected one of 'symmetric', 'departing', got 'leaving'"):
        pb.MomentModel(crossing="leaving")
    with pytest.raises(ValueError, match="impact: expected one of"):
        MomentBalance(anonymous(_row(2)), impact="sticky")


@pytest.mark.slow  # over 12 s on 2 cores: the default suite stays within 5 minutes
def test_vmap_over_scenes_matches_one_by_one():
    base = anonymous(_row(3))
    gaps = jnp.asarray([0.02, 0.05, 0.1])

    def final(g):
        model = MomentBalance(base.replace(gap=g))
        y, ok = final_state_adaptive(model.vector_field, model.initial_state(), 8.0, "tsit5", 1e-8, 1e-12, 2**14, "forward", "mesh", None)
        return y.collision_work, ok

    work, ok = jax.vmap(final)(gaps)
    assert np.all(np.asarray(ok))
    for i, g in enumerate(gaps):
        one = pb.simulate(base.replace(gap=float(g)), 8.0, model="moments", n_save=2)
        np.testing.assert_allclose(np.asarray(work[i]), np.asarray(one.collision_work[-1]), rtol=1e-6)


@functools.lru_cache(maxsize=None)
def _gradient_and_differences() -> tuple[np.ndarray, np.ndarray]:
    """d(total collision work at 6 s)/d(gap) of an unequal row of three: forward mode through
    Tsit5 (``pb.sensitivity``) and central differences of tight solves (h = 1e-4; the same to
    4e-8 at h = 1e-5 and 1e-6)."""
    scene = _row(3)
    sens = pb.sensitivity(scene, 6.0, model="moments", of="total_collision_work", wrt=("gap",))

    def total(gap):
        r = pb.simulate(scene.replace(gap=gap), 6.0, model="moments", rtol=1e-12, atol=1e-16, n_save=2)
        return float(np.sum(np.asarray(r.collision_work[-1])))

    g, h = np.asarray(scene.gap), 1e-4
    fd = []
    for i in range(2):
        up, down = g.copy(), g.copy()
        up[i] += h
        down[i] -= h
        fd.append((total(up) - total(down)) / (2 * h))
    return np.asarray(sens.jacobian["gap"]), np.asarray(fd)


@pytest.mark.slow  # a forward-mode program of its own (26 s on 2 cores): the default suite stays within 5 minutes
def test_gradient_matches_central_differences():
    """Measured: 4e-9 (pair 1) and 2.2e-5 (pair 2) relative. The forward-mode derivative is that
    of the discrete solution; it is the same at rtol 1e-10 and 1e-12 and with steps capped at
    1 ms, so the 2e-5 is not the step size; the right-hand side's own derivative matches central
    differences to 1e-10. On the reference row the two agree to 1e-9."""
    ad, fd = _gradient_and_differences()
    np.testing.assert_allclose(ad, fd, rtol=1e-4)


@pytest.mark.slow  # the program of the test above
@pytest.mark.xfail(strict=True, reason="pair 2: 2.2e-5 relative between forward mode and central differences (measured)")
def test_gradient_matches_central_differences_to_1e_6():
    ad, fd = _gradient_and_differences()
    np.testing.assert_allclose(ad, fd, rtol=1e-6)


def test_moment_options_are_refused_by_name():
    scene = pb.preset("reference")
    with pytest.raises(ValueError, match="energy0"):
        pb.simulate(scene, 1.0, model="moments", energy0=1.0)
    with pytest.raises(ValueError, match="solver: 'paper'"):
        pb.simulate(scene, 1.0, model="moments", solver="paper")
    with pytest.raises(ValueError, match="width_check"):
        pb.simulate(scene, 1.0, model="moments", width_check=True)
    with pytest.raises(ValueError, match="model: unknown 'moment'"):
        pb.simulate(scene, 1.0, model="moment")
    with pytest.raises(ValueError, match="bandwidth"):
        pb.MomentModel(bandwidth=0)
    with pytest.raises(TypeError, match=r"simulate\(\) got 'regularisation': give it on the model object"):
        pb.simulate(scene, 1.0, model="moments", regularisation=pb.Regularisation())
    with pytest.raises(AttributeError, match="phase"):
        _moments("reference").phase  # noqa: B018


# Fuzz scenes (pb.random_case) of two row lengths, three each, with one step budget (one compile
# per length): each solves, finite, books closed. benchmarks/moments.py runs the fuzz set itself
# (and counts the scenes the model refuses, § 11.7).
FUZZ_SEEDS = (11, 14, 35, 38, 60, 65)


@pytest.mark.parametrize("seed", FUZZ_SEEDS)
def test_fuzz_scenes_solve_with_closed_books(seed):
    import warnings

    case = pb.random_case(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        r = pb.simulate(case.scene, case.t1, model="moments", n_save=2, max_steps=2**17)
    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(r.state)]
    assert all(np.all(np.isfinite(x)) for x in leaves)
    put_in = float(np.sum(np.asarray(r.input_work[-1])))
    assert abs(float(r.balance_error[-1])) <= 1e-12 * put_in
    assert np.all(np.asarray(r.collision_work[-1]) >= 0)


def test_a_second_moment_gone_indefinite_is_refused():
    """Fuzz scene 42: a band of 2.28–8.35 Hz above both resonances (1.24 and 0.43 Hz) and light
    damping (η = 0.009). The equivalent input term Q = −(A C_lin + C_lin Aᵀ) is indefinite there;
    the Lyapunov transient from rest drives ⟨u₂²⟩ below zero, it has not recovered by t1 = 9.9 s
    (impacts or not: the same with gaps of 1 km), and the solve with ``input="equivalent"`` is
    refused, naming the variance, instead of returned (docs/model.md § 11.7)."""
    import warnings

    case = pb.random_case(42)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        with pytest.raises(pb.SolveError, match="left its domain at t = 9.877 s: oscillator 2's displacement variance is negative"):
            pb.simulate(case.scene, case.t1, model=pb.MomentModel(input="equivalent"), n_save=2)


# -- the spectral input (docs/model.md § 11.7) ------------------------------------------------------
def _spectral_closed_form(model: MomentBalance, t: float) -> np.ndarray:
    """The contact-free second moment at t from rest under the model's own spectral components:
    zᵣ(t) = Re Σⱼ cⱼ gᵣⱼ(t), gᵣⱼ = (iωⱼ − Aᵣ)⁻¹(e^{iωⱼt} − e^{Aᵣt})(−e_v)e^{−iωⱼτᵣ}, so
    E[zᵣzₛᵀ] = Σⱼ σⱼ² Re[gᵣⱼ gₛⱼᴴ] (dense, 2n × 2n): positive semi-definite by construction."""
    from powerbalance._direct._ground_motion import arrival_delays

    a, nodes, w = np.asarray(model.drift), np.asarray(model.nodes), np.asarray(model.node_weights)
    tau = np.asarray(arrival_delays(model.scene))
    n = a.shape[0]
    g = np.zeros((n, nodes.size, 2), complex)
    for r in range(n):
        decay = scipy.linalg.expm(a[r] * t) @ np.array([0.0, -1.0])
        for j, om in enumerate(nodes):
            rhs = np.exp(1j * om * t) * np.array([0.0, -1.0]) - decay
            g[r, j] = np.linalg.solve(1j * om * np.eye(2) - a[r], rhs) * np.exp(-1j * om * tau[r])
    flat = g.transpose(1, 0, 2).reshape(nodes.size, 2 * n)
    return np.einsum("j,ja,jb->ab", w, flat, np.conj(flat)).real


@pytest.mark.slow  # the spectral input's own program (10-17 s on 2 cores): the default suite stays within 5 minutes
def test_spectral_input_without_contacts_is_the_exact_transient_from_rest():
    """Fuzz scene 42 with gaps of 1 km: where the equivalent input takes ⟨u₂²⟩ below zero, the
    spectral input's second moment equals the closed-form response to its spectral components
    (positive by construction) at every saved time, and settles on C_lin."""
    case = pb.random_case(42)
    scene = case.scene.replace(gap=np.full(case.scene.n - 1, 1e3))
    r = pb.simulate(scene, 4.0, model=pb.MomentModel(input="spectral"), ts=np.linspace(0, 4.0, 5), rtol=1e-10, atol=1e-14)
    b = r.model.bandwidth
    for i, t in enumerate(np.asarray(r.ts)):
        exact = _spectral_closed_form(r.model, float(t))
        ours = _dense(np.asarray(r.state.second_moment[i]), b)
        assert np.max(np.abs(ours - exact)) <= 1e-9 * np.max(np.abs(exact)) + 1e-300
        assert np.linalg.eigvalsh(0.5 * (exact + exact.T)).min() >= -1e-12 * np.abs(exact).max()


def test_spectral_stationary_covariance_matches_the_block_quadrature():
    """The spectral input's node set (one for the row) reproduces C_lin of the per-block
    quadrature (itself within 1e-8 of SciPy's adaptive quad) to 1e-8 of the largest entry, and at
    those moments its input term equals the equivalent one, −(A C_lin + C_lin Aᵀ)."""
    from powerbalance._models._moments import _row_receptance

    @eqx.filter_jit
    def check(scene):
        model = MomentBalance(scene, bandwidth=2, input="spectral")
        blocks = stationary_covariance(scene, model.bandwidth)
        chi = model.node_weights[None, :, None] * jnp.conj(_row_receptance(scene, model.nodes))  # χ* = σ² h̄
        q, _, rate = model._spectral_input(0.0, jnp.stack([chi.real, chi.imag], -1))
        return model, blocks, chi, q, rate

    # the reference and Kanai–Tajimi share one program (n = 5), fuzz scene 42 (n = 2) another
    for scene in (pb.preset("reference"), pb.preset("kanai_tajimi"), pb.random_case(42).scene):
        model, blocks, chi, q, rate = check(anonymous(scene))
        assert float(jnp.max(jnp.abs(model.stationary - blocks))) <= 1e-8 * float(jnp.max(jnp.abs(blocks)))
        assert float(jnp.max(jnp.abs(q - model.input_term))) <= 1e-12 * float(jnp.max(jnp.abs(model.input_term)))
        assert max(float(jnp.max(jnp.abs(x))) for x in rate) <= 1e-12 * float(jnp.max(jnp.abs(chi)))


@pytest.mark.slow  # the spectral input's own program (10-17 s on 2 cores): the default suite stays within 5 minutes
def test_auto_input_solves_the_scene_the_equivalent_input_refuses():
    """Fuzz scene 42 with its contacts: ``input="auto"`` (the default) falls back on the spectral
    input, every saved variance is ≥ 0, and the books close to 1e-13 of the input."""
    case = pb.random_case(42)
    r = pb.simulate(case.scene, case.t1, model="moments", n_save=9)
    assert r.model.input == "spectral"
    worst, _ = r.model.negative_variance(r.state)
    assert worst >= -1e-12
    put_in = float(np.sum(np.asarray(r.input_work[-1])))
    assert abs(float(r.balance_error[-1])) <= 1e-13 * put_in
    assert float(np.sum(r.collision_work[-1])) > 0
    with pytest.raises(ValueError, match="input: expected one of 'equivalent', 'spectral', 'auto', got 'white'"):
        pb.MomentModel(input="white")


# -- the restoring impact law (docs/model.md § 11.3) ----------------------------------------------
def _contact_by_integration(kappa: float, zeta: float) -> tuple[float, float]:
    """λ(κ, ζ) and j(κ, ζ) by SciPy: D'' = −κ − max(D + 2ζD', 0) while D > 0, from D = 0, D' = 1, to
    the exit. The loss fraction is 2∫(F − D)D' dτ (the dashpot's work and the spring energy the
    no-tension cut leaves behind); the contact force's impulse over m_iV is ∫F dτ."""
    def f(t, y):
        d, dp, _, _ = y
        force = max(d + 2 * zeta * dp, 0.0) if d > 0 else 0.0
        return [dp, -kappa - force, (force - d) * dp if d > 0 else 0.0, force]

    def out(t, y):
        return y[0] if t > 1e-9 else 1.0

    out.terminal, out.direction = True, -1
    sol = scipy.integrate.solve_ivp(f, [0, 200], [0.0, 1.0, 0.0, 0.0], events=out, rtol=1e-11, atol=1e-13, max_step=1e-3)
    return 2 * sol.y[2, -1], sol.y[3, -1]


@pytest.mark.slow  # twelve SciPy integrations of the contact (8 s): the default suite stays within 5 minutes
def test_contact_impulse_table_against_integration_and_the_free_impact():
    """The tabulated contact impulse j(κ, ζ) (``impact="contact"``) equals the integrated one to 2e-3,
    and at κ = 0 it is the free impact's 1 + ε; it falls with κ (the springs take over the rebound)."""
    from powerbalance._models._moments import _contact_impulse

    for kappa, zeta in [(0.0, 0.486), (0.3, 0.486), (1.73, 0.486), (0.05, 0.2), (5.0, 1.5), (20.0, 0.05)]:
        assert abs(float(_contact_impulse(kappa, zeta)) - _contact_by_integration(kappa, zeta)[1]) <= 2e-3
    for zeta in (0.05, 0.486, 1.5):
        eps = float(kelvin_voigt_restitution(jnp.asarray(zeta)))
        assert abs(float(_contact_impulse(0.0, zeta)) - (1 + eps)) <= 2e-3
    values = [float(_contact_impulse(k, 0.486)) for k in (0.0, 0.3, 1.0, 3.0, 10.0)]
    assert all(a > b for a, b in zip(values, values[1:]))


@pytest.mark.slow  # nine SciPy integrations of the contact (5 s): the default suite stays within 5 minutes
def test_restoring_loss_table_against_integration_and_the_free_impact():
    """The tabulated loss fraction equals the integrated one to 2e-3 (worst measured 1.6e-3, the
    bilinear interpolation), and at κ = 0 it is the free impact's 1 − ε² (ε of
    :func:`kelvin_voigt_restitution`)."""
    from powerbalance._models._moments import _loss_fraction

    for kappa, zeta in [(0.0, 0.486), (0.3, 0.486), (1.73, 0.486), (0.05, 0.2), (5.0, 1.5), (20.0, 0.05)]:
        assert abs(float(_loss_fraction(kappa, zeta)) - _contact_by_integration(kappa, zeta)[0]) <= 2e-3
    for zeta in (0.05, 0.486, 1.5):
        eps = float(kelvin_voigt_restitution(jnp.asarray(zeta)))
        assert abs(float(_loss_fraction(0.0, zeta)) - (1 - eps**2)) <= 2e-3


def test_restoring_law_reproduces_a_two_oscillator_impact():
    """Two oscillators of the reference (m = 1, k = 10 and 14) meet at the gap with relative speed
    0.04 m/s, the pull of their springs 0.976 m/s² (κ = 1.73): the energy the contact takes is 0.294
    of ½m_iV² by integration of the two masses, against 0.906 for a free impact, and the contact
    force's impulse is the tabulated j(κ, ζ) (``impact="contact"``)."""
    from powerbalance._models._moments import _contact_impulse, _loss_fraction

    m, k, gap, kc = np.array([1.0, 1.0]), np.array([10.0, 14.0]), 0.1, 100.0
    c, mi, zeta = 0.1 * k / np.sqrt(k / m), 0.5, 0.486
    cc = zeta * 2 * np.sqrt(kc * mi)
    u1, v_rel = 0.006, 0.04

    def f(t, y):
        u, v = y[:2], y[2:4]
        d, dd = u[0] - u[1] - gap, v[0] - v[1]
        force = max(kc * d + cc * dd, 0.0) if d > 0 else 0.0
        acc = (-k * u - c * v + np.array([-force, force])) / m
        return np.r_[v, acc, (force - kc * d) * dd if d > 0 else 0.0, force]

    def leave(t, y):
        return y[0] - y[1] - gap + (1e-12 if t < 1e-6 else 0.0)

    leave.terminal, leave.direction = True, -1
    y0 = np.r_[u1 + gap, u1, v_rel / 2, -v_rel / 2, 0.0, 0.0]
    sol = scipy.integrate.solve_ivp(f, [0, 2], y0, events=leave, rtol=1e-10, atol=1e-13, max_step=1e-4)
    loss = sol.y[4, -1] / (0.5 * mi * v_rel**2)
    impulse = sol.y[5, -1] / (mi * v_rel)  # the contact force's, over m_iV
    pull = k[0] * (u1 + gap) - k[1] * u1
    kappa = pull / (np.sqrt(kc / mi) * v_rel)
    assert loss == pytest.approx(0.2937, abs=1e-3)
    assert float(_loss_fraction(kappa, zeta)) == pytest.approx(loss, abs=1e-2)
    # the contact pushes with 0.265 m_iV where the rebound is m_iV(1 + ε) = 1.84 m_iV: the springs give the rest
    exit_speed = float(-(sol.y[2, -1] - sol.y[3, -1])) / v_rel
    assert impulse == pytest.approx(0.2650, abs=1e-3)
    assert exit_speed == pytest.approx(0.835, abs=1e-3)
    assert float(_contact_impulse(kappa, zeta)) == pytest.approx(impulse, abs=2e-2)


@pytest.mark.slow  # a program each (10 s on 2 cores): the default suite stays within 5 minutes
@pytest.mark.parametrize("impact, crossing", [("restoring", "symmetric"), ("contact", "symmetric"), ("contact", "departing"),
                                              ("free", "departing")])
def test_impact_laws_keep_the_books(impact, crossing):
    """At an arbitrary positive state of a 3-oscillator row, d/dt Σ Eᵣ equals input − internal −
    collision power to round-off with each impact law and crossing rule (the identity holds for
    any ε, and for the contact law's kick by the choice of its square)."""
    scene = anonymous(_row(3))
    model = MomentBalance(scene, impact=impact, crossing=crossing)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(6, 6))
    dense = a @ a.T * 1e-3 + np.diag(np.full(6, 2e-3))
    b = model.bandwidth
    band = np.zeros((2 * b + 1, 3, 2, 2))
    for k in range(-b, b + 1):
        for r in range(3):
            if 0 <= r + k < 3:
                band[b + k, r] = dense[2 * r:2 * r + 2, 2 * (r + k):2 * (r + k) + 2]
    y = model.initial_state()
    y = MomentState(jnp.asarray(band), jnp.asarray(rng.normal(size=(3, 2)) * 1e-3), y.collision_work, y.internal_work, y.input_work)
    dy = eqx.filter_jit(model.vector_field)(0.0, y)
    d_energy = float(jnp.sum(model.energy(dy)))
    balance = float(jnp.sum(dy.input_work) - jnp.sum(dy.internal_work) - jnp.sum(dy.collision_work))
    assert float(jnp.sum(dy.collision_work)) > 0
    assert abs(d_energy - balance) <= 1e-13 * float(jnp.sum(dy.input_work))


@pytest.mark.slow  # five programs of the spectral input (one per row length), 1-2 min on 2 cores
@pytest.mark.parametrize("seed", [1, 16, 64, 95, 147])
def test_scenes_the_equivalent_input_refused_solve(seed):
    """Five of the 57 fuzz scenes the equivalent input refuses (``benchmarks/results/moments_fuzz.csv``;
    ``benchmarks/inputs.py`` solves all 57): with the default ``input="auto"`` each solves with the
    spectral input, every saved variance ≥ 0, the books within 1e-13 of the input."""
    import warnings

    case = pb.random_case(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        with pytest.raises(pb.SolveError, match="left its domain"):
            pb.simulate(case.scene, case.t1, model=pb.MomentModel(input="equivalent"), n_save=2)
        r = pb.simulate(case.scene, case.t1, model="moments", n_save=9)
    assert r.model.input == "spectral"
    assert r.model.negative_variance(r.state)[0] >= -1e-12
    assert abs(float(r.balance_error[-1])) <= 1e-13 * float(np.sum(np.asarray(r.input_work[-1])))


def _impacts_at_rest_speed(scene, speed=0.0, **options):
    """The impact terms of ``MomentBalance(scene, **options)`` at a state whose pairs' displacement
    and velocity are uncorrelated and whose first oscillator moves at the mean ``speed`` (so the
    conditional mean crossing speed of pair 1 is μ_c = speed; 0 by default)."""
    n = scene.n
    # the impact terms do not read the stationary covariance: a zero one spares its quadrature
    model = MomentBalance(scene, stationary=jnp.zeros((2 * n - 1, n, 2, 2)), **options)
    b = model.bandwidth
    mean = np.zeros((n, 2))
    mean[0, 1] = speed
    band = np.zeros((2 * b + 1, n, 2, 2))
    band[b] = np.diag([4e-4, 4e-3])  # every oscillator σ_u = 0.02 m, σ_u̇ = 0.063 m/s, independent
    band[b] += mean[:, :, None] * mean[:, None, :]  # the raw second moment M = C + μμᵀ
    return model.impacts(jnp.asarray(band), jnp.asarray(mean))


def test_departing_crossings_count_the_arrivals_among_the_pairs_at_the_gap():
    """``crossing="departing"``: at μ_c = 0 with the free impact, the arrivals' share of the density
    at the gap is ε/(1 + ε) (a departure at εV spends 1/ε as long there), so the rate is 2ε/(1 + ε)
    of the symmetric rule's and every rate-weighted moment with it, and at a mean approach speed
    1/(1 + Φ(μ_c/s_c)(1/ε − 1)); elastic impacts (ε = 1) leave it unchanged."""
    scene = anonymous(_row(2, gap=0.03))
    eps = float(MomentBalance(scene).restitution[0])
    sym, dep = _impacts_at_rest_speed(scene), _impacts_at_rest_speed(scene, crossing="departing")
    assert 0.2 < eps < 0.6
    assert float(sym["rate"][0]) > 1e-3
    for key in ("rate", "j1", "j2", "loss"):
        assert float(dep[key][0]) == pytest.approx(2 * eps / (1 + eps) * float(sym[key][0]), rel=1e-12)
    # off zero mean speed: D = 1 + Φ(μ_c/s_c)(1/ε − 1), s_c² = Var u̇₁ + Var u̇₂
    speed, s_c = 0.05, float(np.sqrt(8e-3))
    d = 1 + scipy.stats.norm.cdf(speed / s_c) * (1 / eps - 1)
    fast_sym, fast_dep = _impacts_at_rest_speed(scene, speed), _impacts_at_rest_speed(scene, speed, crossing="departing")
    assert float(fast_dep["rate"][0]) == pytest.approx(float(fast_sym["rate"][0]) / d, rel=1e-12)
    elastic = anonymous(_row(2, gap=0.03, contact_loss_factor=0.0))
    assert float(MomentBalance(elastic).restitution[0]) == pytest.approx(1.0, abs=1e-12)
    a, c = _impacts_at_rest_speed(elastic), _impacts_at_rest_speed(elastic, crossing="departing")
    assert float(c["rate"][0]) == pytest.approx(float(a["rate"][0]), rel=1e-12)


def test_contact_law_kicks_with_the_contact_impulse_and_loses_the_restoring_loss():
    """``impact="contact"`` takes the restoring law's loss, and kicks with the contact force's
    impulse, less than the restoring law's m_iV(1 + ε(V)) (the springs give the rest of the
    rebound): ν⟨L⟩ equal, ν⟨J⟩ smaller, and ν⟨J²⟩ = 2m_i(ν⟨JV⟩ − ν⟨L⟩)."""
    scene = anonymous(_row(2, gap=0.03))
    rest, cont = _impacts_at_rest_speed(scene, impact="restoring"), _impacts_at_rest_speed(scene, impact="contact")
    assert float(cont["loss"][0]) == pytest.approx(float(rest["loss"][0]), rel=1e-12)
    assert float(cont["rate"][0]) == pytest.approx(float(rest["rate"][0]), rel=1e-12)
    assert float(cont["j1"][0]) < 0.95 * float(rest["j1"][0])
    mass = np.asarray(scene.mass)
    m_i = 1.0 / (1.0 / mass[0] + 1.0 / mass[1])
    # zero mean speed: ν⟨JV⟩ = ν⟨J(V − μ_ẋ)⟩
    assert float(cont["j2"][0]) == pytest.approx(2 * m_i * (float(cont["jv"][0]) - float(cont["loss"][0])), rel=1e-12)
    assert float(rest["j2"][0]) > float(cont["j2"][0])
    free = _impacts_at_rest_speed(scene)
    assert float(rest["loss"][0]) < float(free["loss"][0])
