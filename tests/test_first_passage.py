"""The integral equation of the first-passage density (docs/model.md § 13.2): E[X⁺Y⁺] against
SciPy's quadrature and its closed-form limits, the joint up-crossing rate against an explicit
four-variate conditioning written apart, its limits (independence at long lags, a stationary
motion's rate a function of the lag alone), and the first-passage probability's limits (zero
where the motion is at rest, the Poisson law where crossings are rare and independent)."""

import numpy as np
import pytest
import scipy.integrate
import scipy.stats
import jax
import jax.numpy as jnp

from powerbalance._relations import _first_passage
from powerbalance._relations._crossing import upcrossing_rate

# compiled once each (op by op, the T × T × nodes arrays cost seconds)
positive_part_product = jax.jit(_first_passage.positive_part_product)
joint_upcrossing_rate = jax.jit(_first_passage.joint_upcrossing_rate)
first_passage_integral = jax.jit(_first_passage.first_passage_integral, static_argnames=("dt", "qualified"))


def _positive_part_product_quad(m1, s1, m2, s2, rho):
    cov = [[s1 * s1, rho * s1 * s2], [rho * s1 * s2, s2 * s2]]
    pdf = scipy.stats.multivariate_normal([m1, m2], cov).pdf
    value, _ = scipy.integrate.dblquad(lambda y, x: x * y * pdf([x, y]), 0, m1 + 12 * s1, 0, m2 + 12 * s2,
                                       epsabs=1e-13, epsrel=1e-11)
    return value


@pytest.mark.parametrize("m1, s1, m2, s2, rho", [
    (0.0, 1.0, 0.0, 1.0, 0.0), (0.3, 0.7, -0.2, 1.4, 0.6), (-1.5, 0.5, 0.8, 0.9, -0.8), (2.0, 1.0, 1.0, 2.0, 0.95),
    (-0.4, 1.2, -0.6, 0.8, -0.3),
])
def test_positive_part_product_is_the_double_integral(m1, s1, m2, s2, rho):
    """Within the quadrature's measured accuracy (module constants: 2 × 12 nodes; these five
    cases measured within 6e-6 of the scale (|m₁| + s₁)(|m₂| + s₂))."""
    got = float(positive_part_product(*(jnp.asarray(v, float) for v in (m1, s1, m2, s2, rho))))
    scale = (abs(m1) + s1) * (abs(m2) + s2)
    assert abs(got - _positive_part_product_quad(m1, s1, m2, s2, rho)) < 1e-5 * scale


def test_positive_part_product_limits():
    """ρ = 0: E[X⁺]E[Y⁺] with E[X⁺] = sφ(m/s) + mΦ(m/s); ρ = 1 and X = Y: E[(X⁺)²] =
    (m² + s²)Φ(m/s) + msφ(m/s)."""
    m, s = 0.4, 0.9
    first = s * scipy.stats.norm.pdf(m / s) + m * scipy.stats.norm.cdf(m / s)
    got = float(positive_part_product(*(jnp.asarray(v, float) for v in (m, s, -m, 2 * s, 0.0))))
    other = 2 * s * scipy.stats.norm.pdf(-m / (2 * s)) - m * scipy.stats.norm.cdf(-m / (2 * s))
    assert abs(got - first * other) < 1e-10  # measured 2e-12
    square = (m * m + s * s) * scipy.stats.norm.cdf(m / s) + m * s * scipy.stats.norm.pdf(m / s)
    got = float(positive_part_product(*(jnp.asarray(v, float) for v in (m, s, m, s, 1.0))))
    assert abs(got - square) < 1e-10


def _oscillator_covariances(ts, omega=3.0, zeta=0.05):
    """Two-time covariances of a stationary oscillator's displacement under white noise
    (R(τ) = σ² e^{−ζω|τ|}(cos ω_d τ + ζω/ω_d sin ω_d|τ|), σ² = 1), and their derivatives."""
    wd = omega * np.sqrt(1 - zeta * zeta)
    a = zeta * omega
    lag = ts[:, None] - ts[None, :]  # t_i − t_j
    u = np.abs(lag)
    e = np.exp(-a * u)
    r = e * (np.cos(wd * u) + a / wd * np.sin(wd * u))
    dr = -e * (omega**2 / wd) * np.sin(wd * u) * np.sign(lag)  # dR/dτ at τ = t_i − t_j
    ddr = -omega**2 * e * (np.cos(wd * u) - a / wd * np.sin(wd * u))  # d²R/dτ²
    # E[x(tᵢ)ẋ(tⱼ)] = −R′(tᵢ − tⱼ), E[ẋ(tᵢ)ẋ(tⱼ)] = −R″(tᵢ − tⱼ)
    return r, -dr, -ddr


def _joint_rate_explicit(level, cxx, cxv, cvv, i, j):
    """ν₂(tⱼ, tᵢ) by explicit conditioning of (xⱼ, xᵢ, ẋⱼ, ẋᵢ) and SciPy's double integral."""
    cov = np.array([
        [cxx[j, j], cxx[i, j], cxv[j, j], cxv[j, i]],
        [cxx[i, j], cxx[i, i], cxv[i, j], cxv[i, i]],
        [cxv[j, j], cxv[i, j], cvv[j, j], cvv[i, j]],
        [cxv[j, i], cxv[i, i], cvv[i, j], cvv[i, i]],
    ])
    sxx, sxv, svv = cov[:2, :2], cov[:2, 2:], cov[2:, 2:]
    gain = sxv.T @ np.linalg.inv(sxx)
    mean = gain @ np.array([level, level])
    cond = svv - gain @ sxv
    density = scipy.stats.multivariate_normal([0, 0], sxx).pdf([level, level])
    s1, s2 = np.sqrt(cond[0, 0]), np.sqrt(cond[1, 1])
    return density * _positive_part_product_quad(mean[0], s1, mean[1], s2, cond[0, 1] / (s1 * s2))


def test_joint_rate_is_the_explicit_conditioning():
    ts = np.linspace(0.0, 6.0, 25)
    cxx, cxv, cvv = _oscillator_covariances(ts)
    level = 1.3
    joint = np.asarray(joint_upcrossing_rate(level, *(jnp.asarray(c) for c in (cxx, cxv, cvv))))
    for i, j in [(3, 1), (10, 2), (24, 0), (17, 16), (12, 5)]:
        assert abs(joint[i, j] - _joint_rate_explicit(level, cxx, cxv, cvv, i, j)) < 1e-9 * max(1.0, joint[i, j])
    assert np.all(np.triu(joint) == 0.0) and np.all(joint >= 0)


def test_joint_rate_is_the_explicit_conditioning_of_a_building_up_motion():
    """A non-stationary motion (E[xẋ] ≠ 0 at equal times): covariances of x = Σ Re(zξ) from
    random node amplitudes z, zᵥ, the same conditioning written apart."""
    rng = np.random.default_rng(7)
    z = rng.normal(size=(9, 30)) + 1j * rng.normal(size=(9, 30))
    zv = rng.normal(size=(9, 30)) + 1j * rng.normal(size=(9, 30))
    cxx, cxv, cvv = (np.real(a @ np.conj(b).T) for a, b in ((z, z), (z, zv), (zv, zv)))
    assert np.min(np.abs(np.diagonal(cxv))) > 0.1
    level = 2.0
    joint = np.asarray(joint_upcrossing_rate(level, *(jnp.asarray(c) for c in (cxx, cxv, cvv))))
    for i, j in [(1, 0), (5, 2), (8, 0), (8, 7), (6, 3)]:
        assert abs(joint[i, j] - _joint_rate_explicit(level, cxx, cxv, cvv, i, j)) < 1e-5 * max(1.0, joint[i, j])


@pytest.mark.slow  # three compiles of the T × T program, 17 s (the default run measured 5:30, over its 5 minutes)
def test_the_probability_is_differentiable_from_rest():
    """d P(t1)/d level by forward-mode and reverse-mode derivatives equals the central
    difference, finite while the motion builds up from rest (rates below 1e-100 count zero)."""
    from powerbalance._analysis import _pounding
    import powerbalance as pb

    ts = np.linspace(0.0, 3.0, 25)
    disp, vel, weights = _pounding._weighted(pb.preset("reference"), ts)
    z, zv = disp[:, :, 0] - disp[:, :, 1], vel[:, :, 0] - vel[:, :, 1]
    p = jax.jit(lambda b: _pounding._integral_probability(b, z, zv, 0.125, weights)[-1])
    for level in (0.05, 0.2, 0.4):
        grad = float(jax.grad(p)(level))
        forward = float(jax.jacfwd(p)(level))
        h = 1e-5 * level
        central = (float(p(level + h)) - float(p(level - h))) / (2 * h)
        assert np.isfinite(grad) and abs(grad - central) <= 1e-5 * abs(central) + 1e-12, (level, grad, central)
        assert abs(forward - grad) <= 1e-9 * abs(grad) + 1e-15


def test_joint_rate_limits():
    """Long lags: the crossings are independent, ν₂ → ν⁺²; a stationary motion: ν₂ a function of
    the lag alone."""
    ts = np.linspace(0.0, 200.0, 101)
    cxx, cxv, cvv = _oscillator_covariances(ts, omega=3.0, zeta=0.1)
    level = 1.0
    joint = np.asarray(joint_upcrossing_rate(level, *(jnp.asarray(c) for c in (cxx, cxv, cvv))))
    nu = float(upcrossing_rate(level, 1.0, 9.0))
    assert abs(joint[100, 0] / nu**2 - 1) < 1e-5  # measured 5.6e-7: the quadrature's accuracy (module constants)
    np.testing.assert_allclose(np.diagonal(joint, -7)[:-1], np.diagonal(joint, -7)[1:], rtol=1e-8)


def test_first_passage_limits():
    """At rest, no crossing; where every crossing is independent of the last (a lag of many
    correlation times between grid points, a high level), the Poisson law 1 − exp(−Σν⁺dt)
    up to its second order; and always a probability in [0, 1] that grows with time."""
    ts = np.linspace(0.0, 400.0, 101)
    cxx, cxv, cvv = _oscillator_covariances(ts, omega=3.0, zeta=0.5)  # correlation e^{−6} a step apart
    dt = 4.0
    level = 3.5
    rate = upcrossing_rate(level, np.diagonal(cxx), np.diagonal(cvv), np.diagonal(cxv))
    p = np.asarray(first_passage_integral(level, *(jnp.asarray(c) for c in (cxx, cxv, cvv)), dt, rate))
    # independent crossings: fᵢ = ν⁺ᵢ(1 − dt Σ_{j<i} fⱼ), the discrete Poisson law
    nu = np.asarray(rate)
    f = np.zeros_like(nu)
    for i in range(len(nu)):
        f[i] = nu[i] * (1 - dt * f[:i].sum())
    poisson = dt * (np.cumsum(f) - 0.5 * f - 0.5 * f[0])
    assert np.max(np.abs(p - poisson)) < 1e-3 * poisson[-1]
    assert abs(poisson[-1] - (-np.expm1(-dt * nu.sum()))) < 0.01  # and it is 1 − exp(−∫ν⁺) to O(ν dt)
    assert np.all(np.diff(p) >= 0) and 0 <= p[0] and p[-1] <= 1
    rest = first_passage_integral(level, *(jnp.zeros((5, 5)) for _ in range(3)), 0.1, jnp.zeros(5))
    assert np.all(np.asarray(rest) == 0.0)


def test_ramp_expectation_is_phi_plus_a_Phi():
    """E[(a + Z)⁺] = φ(a) + aΦ(a) by one erfc (docstring: within 1.4e-12 relative on [−10, 10]),
    against SciPy's own normal functions, where the direct form cancels least (|a| ≤ 8)."""
    a = np.linspace(-8.0, 8.0, 4001)
    exact = scipy.stats.norm.pdf(a) + a * scipy.stats.norm.cdf(a)
    got = np.asarray(jax.jit(_first_passage._ramp_expectation)(jnp.asarray(a)))
    assert np.max(np.abs(got / exact - 1)) < 1e-11


def test_a_fixed_motion_search_is_the_whole_evaluation():
    """A building's peak search computes its covariances and their conditioning once and then
    only the level moves: at every level the same excess as the whole evaluation from the node
    amplitudes (a motion building up from rest: a damped oscillator's amplitudes over 24 nodes)."""
    from powerbalance._analysis import _pounding

    ts = np.arange(40) * 0.125
    w = np.linspace(1.0, 6.0, 24)
    h = 1.0 / (9.0 - w**2 + 0.6j * w)  # an oscillator of ω = 3, ζ = 0.1
    build = 1.0 - np.exp((-0.3 + 3j) * ts)[:, None] * np.ones((1, 24))  # from rest
    z = jnp.asarray(build * h * np.exp(1j * ts[:, None] * w))
    zv = jnp.asarray(1j * w * np.asarray(z))
    weights = jnp.full(24, 0.05)
    fixed = jax.jit(lambda b: _pounding._fixed_motion_excess(z, zv, 0.125, 0.1, weights)(b))
    whole = jax.jit(lambda b: _pounding._integral_excess(b, z, zv, 0.125, 0.1, weights))
    for level in (0.05, 0.1, 0.2):
        b = jnp.asarray([level])
        np.testing.assert_allclose(np.asarray(fixed(b)), np.asarray(whole(b)), rtol=1e-12)


def _coarse(level, cxx, cxv, cvx, cvv, dt, rows, qualified=True):
    var, vvar, own = np.diagonal(cxx), np.diagonal(cvv), np.diagonal(cxv)
    rate = upcrossing_rate(level, var, vvar, own)
    earlier = _first_passage.earlier_of_covariances(*(jnp.asarray(c) for c in (cxx, cxv, cvv)), dt) if qualified else None
    given, q = _first_passage.coarse_conditioning(*(jnp.asarray(a) for a in (var, vvar, own, cxx[rows], cxv[rows], cvx[rows], cvv[rows])),
                                                  rows, earlier)
    return np.asarray(_first_passage.first_passage_coarse(level, given, rate, dt, rows, q)), rate


# the qualified kernel's case slow (its two programs' compiles), the default run within its 5 minutes
@pytest.mark.parametrize("qualified", [pytest.param(True, marks=pytest.mark.slow), False])
def test_coarse_solution_at_every_time_is_the_whole_grids(qualified):
    """Imposed at every time (stride 1) the coarse-time equation is the whole grid's, to round-off,
    with either kernel (qualified, or Rice's joint rate alone)."""
    ts = np.linspace(0.0, 30.0, 41)
    cxx, cxv, cvv = _oscillator_covariances(ts, omega=3.0, zeta=0.05)
    level, dt = 1.5, float(ts[1] - ts[0])
    rows = _first_passage.coarse_times(ts.size, 1)
    coarse, rate = _coarse(level, cxx, cxv, cxv.T, cvv, dt, rows, qualified)
    whole = np.asarray(first_passage_integral(level, *(jnp.asarray(c) for c in (cxx, cxv, cvv)), dt, rate, qualified))
    assert np.max(np.abs(coarse - whole)) < 1e-13 and whole[-1] > 0.3


# 1 s and 20 s: slow (their whole-grid qualified programs' compiles; the default run stays within its 5 minutes)
@pytest.mark.parametrize("t1", [pytest.param(1.0, marks=pytest.mark.slow), 6.0, pytest.param(20.0, marks=pytest.mark.slow)])
def test_coarse_times_keep_the_probability_of_a_building_up_motion(t1):
    """The reference pair 3-4's motion from rest on the 0.125 s grid: the equation imposed at the
    default coarse times (every time for INTEGRAL_DENSE s, then every INTEGRAL_STRIDE-th) against
    every time, at 1.5σ, 2σ and 3σ. Interpolating the density f itself instead of the share
    g = f/ν⁺ left P(1 s) off by 0.010-0.020 here (f rises with ν⁺ from rest). Measured with the
    qualified kernel, over the three levels: P(t1) within 0 (1 s: every time is a coarse one),
    5.9e-4 and 7.7e-6, the history within 0, 5.9e-4 and 3.6e-4 at 1, 6 and 20 s (Rice's joint rate
    alone: 6.8e-4 and 1.7e-5, 6.8e-4 and 3.8e-4)."""
    from powerbalance._analysis import _pounding
    import powerbalance as pb

    ts = np.linspace(0.0, t1, int(round(t1 / 0.125)) + 1)
    disp, vel, weights = _pounding._weighted(pb.preset("reference"), ts)
    root = np.sqrt(np.asarray(weights))  # the weights on both factors (NumPy: no derivative taken)
    z, zv = (disp[:, :, 2] - disp[:, :, 3]) * root, (vel[:, :, 2] - vel[:, :, 3]) * root
    sd = float(np.sqrt(np.max(np.sum(np.abs(np.asarray(z)) ** 2, 1))))
    zr, zi, vr, vi = (np.asarray(f(a)) for f, a in ((np.real, z), (np.imag, z), (np.real, zv), (np.imag, zv)))
    cxx, cxv, cvx, cvv = zr @ zr.T + zi @ zi.T, zr @ vr.T + zi @ vi.T, vr @ zr.T + vi @ zi.T, vr @ vr.T + vi @ vi.T
    rows = _first_passage.coarse_times(ts.size, _pounding.INTEGRAL_STRIDE, int(np.ceil(_pounding.INTEGRAL_DENSE / 0.125)))
    assert rows.size < ts.size or t1 <= _pounding.INTEGRAL_DENSE
    for k in (1.5, 2.0, 3.0):
        coarse, rate = _coarse(k * sd, cxx, cxv, cvx, cvv, 0.125, rows)
        whole = np.asarray(first_passage_integral(k * sd, *(jnp.asarray(c) for c in (cxx, cxv, cvv)), 0.125, rate))
        assert whole[-1] > 1e-3
        assert abs(coarse[-1] - whole[-1]) < 1e-3, (k, coarse[-1], whole[-1])
        assert np.max(np.abs(coarse - whole)) < 1e-3, (k, np.max(np.abs(coarse - whole)))


def test_the_earlier_point_is_a_mean_period_back_by_hermite_interpolation():
    """The qualification's earlier point of a stationary oscillator (σᵥ/σₓ = ω) lies 2π/ω back;
    its Hermite weights on (x_k, ẋ_k, x_{k+1}, ẋ_{k+1}) reproduce a cubic and its derivative
    exactly, and a point before the start is not used."""
    omega, dt = 3.0, 0.25
    count = 40
    k, h, ok = (np.asarray(a) for a in _first_passage.earlier_point(jnp.ones(count), jnp.full(count, omega**2), dt))
    at = np.arange(count) * dt - 2 * np.pi / omega
    assert np.array_equal(ok, at >= 0)
    cubic = np.polynomial.Polynomial([0.3, -1.2, 0.7, 0.25])
    slope = cubic.deriv()
    for j in np.flatnonzero(ok):
        t0 = k[j] * dt
        basis = [cubic(t0), slope(t0), cubic(t0 + dt), slope(t0 + dt)]
        assert abs(h[j] @ basis - cubic(at[j])) < 1e-12
        assert t0 <= at[j] <= t0 + dt


def _qualified_explicit(level, cxx, cxv, cvv, i, j, dt, earlier):
    """The qualified kernel of the pair (tⱼ, tᵢ), written apart: the five-variate covariance of
    (xⱼ, xᵢ, ẋⱼ, ẋᵢ, Wⱼ) with Wⱼ the Hermite combination of (x_k, ẋ_k, x_{k+1}, ẋ_{k+1}),
    conditioned on xⱼ = xᵢ = b; p(b, b)·E[X⁺Y⁺ Φ((b − E[W | X, Y])/sd)] by SciPy's double
    integral, over E[X⁺ P(W < b | X)]/E[X⁺] given xⱼ = b alone (SciPy's quad)."""
    k, h = int(earlier.index[j]), np.asarray(earlier.weights[j])
    names = [("x", j), ("x", i), ("v", j), ("v", i), ("x", k), ("v", k), ("x", k + 1), ("v", k + 1)]

    def cov(a, b):
        (ka, ia), (kb, ib) = a, b
        if ka == "x" and kb == "x":
            return cxx[ia, ib]
        if ka == "x":
            return cxv[ia, ib]
        if kb == "x":
            return cxv[ib, ia]
        return cvv[ia, ib]

    big = np.array([[cov(a, b) for b in names] for a in names])
    mix = np.zeros((5, 8))
    mix[:4, :4] = np.eye(4)
    mix[4, 4:] = h
    full = mix @ big @ mix.T  # (xⱼ, xᵢ, ẋⱼ, ẋᵢ, W)
    sxx, sxr, srr = full[:2, :2], full[:2, 2:], full[2:, 2:]
    gain = sxr.T @ np.linalg.inv(sxx)
    mean = gain @ np.array([level, level])
    cond = srr - gain @ sxr  # (X, Y, W)
    beta = cond[2, :2] @ np.linalg.inv(cond[:2, :2])
    rest = np.sqrt(cond[2, 2] - beta @ cond[:2, 2])
    pdf = scipy.stats.multivariate_normal(mean[:2], cond[:2, :2]).pdf
    below = lambda x, y: scipy.stats.norm.cdf((level - mean[2] - beta @ (np.array([x, y]) - mean[:2])) / rest)
    hi = [mean[0] + 12 * np.sqrt(cond[0, 0]), mean[1] + 12 * np.sqrt(cond[1, 1])]
    qualified, _ = scipy.integrate.dblquad(lambda y, x: x * y * pdf([x, y]) * below(x, y), 0, hi[0], 0, hi[1],
                                           epsabs=1e-14, epsrel=1e-10)
    density = scipy.stats.multivariate_normal([0, 0], sxx).pdf([level, level])
    one = mix[[0, 2, 4]] @ big @ mix[[0, 2, 4]].T  # (xⱼ, ẋⱼ, W)
    g = one[1:, 0] / one[0, 0]
    m, c = g * level, one[1:, 1:] - np.outer(g, one[0, 1:])
    b1 = c[1, 0] / c[0, 0]
    r1 = np.sqrt(c[1, 1] - b1 * c[0, 1])
    sv = np.sqrt(c[0, 0])
    p1 = lambda x: x * scipy.stats.norm.pdf(x, m[0], sv)
    share = (scipy.integrate.quad(lambda x: p1(x) * scipy.stats.norm.cdf((level - m[1] - b1 * (x - m[0])) / r1), 0, m[0] + 12 * sv,
                                  epsabs=1e-14, epsrel=1e-11)[0]
             / scipy.integrate.quad(p1, 0, m[0] + 12 * sv, epsabs=1e-14, epsrel=1e-11)[0])
    return density * qualified / share


def test_the_qualified_kernel_is_the_explicit_conditioning():
    """The qualified kernel of a building-up motion (random node amplitudes) against its
    explicit conditioning written apart (:func:`_qualified_explicit`). The code takes the
    velocity at the later crossing, tilted by its positive part, as Gaussian inside W's
    probability (``qualified_product``, QUALIFIED_NODES a panel); measured: within 3.2e-5 of the
    larger of the two kernels on four pairs, 1.04e-2 on adjacent times (28, 27), whose kernel is
    1e-17 (X and Y nearly one variable, which 8 nodes resolve worst; 3.1e-4 with 12). The qualification
    itself moves the kernel by −36 % to +2.5 % here (so the comparison can tell them apart)."""
    rng = np.random.default_rng(3)
    t = np.arange(30) * 0.25
    w = np.linspace(1.5, 4.5, 24)
    build = 1.0 - np.exp((-0.2 + 3j) * t)[:, None]
    z = build * (rng.normal(size=(1, 24)) + 1j * rng.normal(size=(1, 24))) / (9.0 - w**2 + 0.9j * w) * np.exp(1j * t[:, None] * w)
    zv = np.gradient(z, 0.25, axis=0)
    cxx, cxv, cvv = (np.real(a @ np.conj(b).T) for a, b in ((z, z), (z, zv), (zv, zv)))
    dt, level = 0.25, 1.2 * float(np.sqrt(np.max(np.diagonal(cxx))))
    args = [jnp.asarray(c) for c in (cxx, cxv, cvv)]
    earlier = _first_passage.earlier_of_covariances(*args, dt)
    q = _first_passage.qualification(*args, dt)
    kernel = np.asarray(_first_passage.joint_rate_at(level, _first_passage.conditioning(*args), t.size, q))
    plain = np.asarray(joint_upcrossing_rate(level, *args))
    factors = []
    for i, j, tolerance in [(20, 12, 1e-4), (25, 14, 1e-4), (29, 20, 1e-4), (18, 11, 1e-4), (28, 27, 2e-2)]:
        assert bool(earlier.ok[j])
        explicit = _qualified_explicit(level, cxx, cxv, cvv, i, j, dt, earlier)
        assert abs(kernel[i, j] - explicit) < tolerance * max(explicit, plain[i, j]), (i, j, kernel[i, j], explicit, plain[i, j])
        factors.append(explicit / plain[i, j])
    assert min(factors) < 0.7 and max(factors) > 1.02  # measured 0.64 and 1.025


def test_the_earlier_points_moments_from_node_amplitudes_are_the_covariances():
    """What the pounding programs compute from the node amplitudes (W's own amplitudes, the
    Hermite rows gathered) equals :func:`earlier_of_covariances` of the full two-time covariances."""
    from powerbalance._analysis import _pounding

    rng = np.random.default_rng(5)
    t = np.arange(36) * 0.125
    w = np.linspace(1.0, 6.0, 20)
    z = (1.0 - np.exp((-0.3 + 3j) * t)[:, None]) * (rng.normal(size=(1, 20)) + 1j * rng.normal(size=(1, 20))) * np.exp(1j * t[:, None] * w)
    zv = 1j * w * z + rng.normal(size=z.shape) * 0.1
    weights = rng.uniform(0.5, 1.5, 20)
    cxx, cxv, cvv = (np.real((a * weights) @ np.conj(b).T) for a, b in ((z, z), (z, zv), (zv, zv)))
    want = _first_passage.earlier_of_covariances(*(jnp.asarray(c) for c in (cxx, cxv, cvv)), 0.125)
    got = _pounding._earlier(jnp.asarray(z), jnp.asarray(zv), jnp.asarray(weights), jnp.asarray(np.diagonal(cxx)),
                             jnp.asarray(np.diagonal(cvv)), 0.125)
    assert np.array_equal(np.asarray(got.index), np.asarray(want.index)) and np.array_equal(np.asarray(got.ok), np.asarray(want.ok))
    assert np.asarray(want.ok).sum() > 10
    for name in ("cx", "cv", "var"):
        np.testing.assert_allclose(np.asarray(getattr(got, name)), np.asarray(getattr(want, name)), rtol=1e-12, atol=1e-14)
