"""Spectra, envelopes, recorded motions and the input power under them (docs/model.md § 12)."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

import powerbalance as pb
from powerbalance._direct._ground_motion import _series, band_amplitudes, record_coefficients, record_length

DATA = Path(__file__).parent / "data"
EL_CENTRO = DATA / "elCentro.AT2"
KT = pb.KanaiTajimi(2.5, 0.6)
CP = pb.CloughPenzien(2.5, 0.6, 0.25, 0.6)
REF = pb.preset("reference")


def _quiet(scene, **fields):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        return scene.replace(**fields)


# -- spectra -----------------------------------------------------------------------------------
def test_kanai_tajimi_closed_forms():
    """S(0) = 1, S(f_g) = (1 + 4ζ²)/(4ζ²), S → 4ζ²/r² far above f_g, and ∫₀^∞ S df =
    π f_g (1 + 4ζ²)/(4ζ) (the variance of the filtered motion per unit bedrock level)."""
    fg, z = 2.5, 0.6
    assert float(KT.shape(0.0)) == 1.0
    np.testing.assert_allclose(float(KT.shape(fg)), (1 + 4 * z * z) / (4 * z * z), rtol=1e-14)
    r = 1e3
    np.testing.assert_allclose(float(KT.shape(r * fg)) * r * r / (4 * z * z), 1.0, rtol=1e-5)
    area = quad(lambda f: float(KT.shape(f)), 0, np.inf, limit=400)[0]
    np.testing.assert_allclose(area, math.pi * fg * (1 + 4 * z * z) / (4 * z), rtol=1e-8)


def test_clough_penzien_is_kanai_tajimi_high_passed():
    """S_CP = S_KT · r_f⁴/((1 − r_f²)² + 4ζ_f² r_f²): → (f/f_f)⁴ at f → 0, so ∫ G/ω⁴ converges
    (finite ground displacement), and equal to Kanai–Tajimi far above f_f."""
    f = np.array([1e-3, 0.1, 1.0, 2.5, 50.0])
    rf2 = (f / 0.25) ** 2
    hp = rf2**2 / ((1 - rf2) ** 2 + 4 * 0.36 * rf2)
    np.testing.assert_allclose(np.asarray(CP.shape(f)), np.asarray(KT.shape(f)) * hp, rtol=1e-14)
    np.testing.assert_allclose(float(CP.shape(1e-4)) / (1e-4 / 0.25) ** 4, 1.0, rtol=1e-6)
    g = lambda f: float(CP.shape(f)) / (2 * math.pi * f) ** 4  # noqa: E731
    displacement = quad(g, 0, 10, limit=400, points=[0.25, 2.5])[0] + quad(g, 10, np.inf)[0]
    assert math.isfinite(displacement) and displacement > 0


def test_table_spectrum_interpolates_and_is_zero_outside():
    t = pb.TableSpectrum([1.0, 2.0, 4.0], [0.0, 2.0, 1.0])
    np.testing.assert_allclose(np.asarray(t.shape([0.5, 1.5, 3.0, 4.0, 5.0])), [0.0, 1.0, 1.5, 1.0, 0.0])
    s = _quiet(REF, spectrum=t, psd=1.0, band=[0.0, 3.0])
    np.testing.assert_allclose(np.asarray(s.spectrum.density(jnp.array([3.0, 3.5]), s.psd, s.band)), [1.5, 0.0])


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: pb.TableSpectrum([1.0, 1.0], [1.0, 2.0]), r"table frequencies\[1\]: must be >= 0 and increasing, got 1.0"),
        (lambda: pb.TableSpectrum([0.0, 1.0], [1.0, -2.0]), r"table values\[1\]: must be >= 0, got -2.0"),
        (lambda: pb.TableSpectrum([0.0, 1.0], [1.0]), "two lists of the same length"),
        (lambda: pb.KanaiTajimi(-2.5, 0.6), "kanai-tajimi ground_frequency: must be finite and > 0, got -2.5"),
        (lambda: pb.KanaiTajimi(2.5, "0.6"), "kanai-tajimi ground_damping: expected a number, got '0.6'"),
        (lambda: pb.CloughPenzien(2.5, 0.6, 0.0, 0.6), "clough-penzien high_pass_frequency: must be finite and > 0, got 0.0"),
        (lambda: pb.RiseHoldDecay(0.0, 1.0, 1.0), "rise-hold-decay rise: must be finite and > 0, got 0.0"),
        (lambda: pb.DifferenceOfExponentials(2.0, 1.0), "exponentials rise_rate: must exceed decay_rate = 2.0, got 1.0"),
        (lambda: REF.replace(spectrum="kanai-tajimi"), "spectrum: expected a Spectrum"),
    ],
)
def test_bad_excitation_values_name_the_parameter(make, message):
    with pytest.raises(ValueError, match=message):
        make()


# -- envelopes ---------------------------------------------------------------------------------
def test_rise_hold_decay_values_and_energy():
    """e = (t/t_r)², 1, exp(−(t − t_r − t_h)/t_d); ∫₀^∞ e² dt = t_r/5 + t_h + t_d/2."""
    e = pb.RiseHoldDecay(2.0, 3.0, 4.0)
    np.testing.assert_allclose(np.asarray(e(jnp.array([-1.0, 1.0, 2.0, 4.0, 9.0]))), [0.0, 0.25, 1.0, 1.0, math.exp(-1)], rtol=1e-15)
    energy = sum(quad(lambda t: float(e(t)) ** 2, a, b)[0] for a, b in [(0, 2), (2, 5), (5, np.inf)])
    np.testing.assert_allclose(energy, 2 / 5 + 3 + 4 / 2, rtol=1e-10)
    np.testing.assert_allclose(float(e.energy()), 2 / 5 + 3 + 4 / 2, rtol=1e-15)


def test_difference_of_exponentials_peaks_at_one():
    """Peak 1 at t* = ln(β/α)/(β − α); ∫₀^∞ e² = (1/(2α) − 2/(α + β) + 1/(2β))/c²."""
    a, b = 0.25, 1.5
    e = pb.DifferenceOfExponentials(a, b)
    t_star = math.log(b / a) / (b - a)
    c = math.exp(-a * t_star) - math.exp(-b * t_star)
    np.testing.assert_allclose(float(e(t_star)), 1.0, rtol=1e-14)
    assert float(e(-0.5)) == 0.0 and float(e(t_star * 1.01)) < 1.0
    energy = quad(lambda t: float(e(t)) ** 2, 0, np.inf, limit=200)[0]
    np.testing.assert_allclose(energy, (1 / (2 * a) - 2 / (a + b) + 1 / (2 * b)) / c**2, rtol=1e-9)
    np.testing.assert_allclose(float(e.energy()), energy, rtol=1e-9)


# -- records -----------------------------------------------------------------------------------
def test_el_centro_record_reads_in_metres_per_second_squared():
    r = pb.read_at2(EL_CENTRO)
    assert r.acceleration.size == 1559 and r.time_step == 0.02
    np.testing.assert_allclose(r.acceleration[:3], np.array([0.00630, 0.00364, 0.00099]) * 9.80665, rtol=1e-14)
    np.testing.assert_allclose(r.peak / 9.80665, 0.31882, rtol=1e-12)  # the 1940 NS component's 0.319 g
    np.testing.assert_allclose(r.duration, 31.16)


def test_truncated_record_and_bad_header_are_named(tmp_path):
    lines = EL_CENTRO.read_text().splitlines()
    short = tmp_path / "short.AT2"
    short.write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(ValueError, match=r"short.AT2': header says NPTS = 1559, the file holds 1536 values \(truncated\?\)"):
        pb.read_at2(short)
    bad = tmp_path / "bad.AT2"
    bad.write_text("\n".join(lines[:3] + ["1559 points, every 0.02 s"] + lines[4:]) + "\n")
    with pytest.raises(ValueError, match=r"bad.AT2' line 4: expected 'NPTS= <count>, DT= <step> SEC'"):
        pb.read_at2(bad)
    garbled = tmp_path / "garbled.AT2"
    garbled.write_text("\n".join(lines[:10] + ["0.1 0.2 x0.3"] + lines[11:]) + "\n")
    with pytest.raises(ValueError, match=r"garbled.AT2' line 11: expected numbers, got 'x0.3'"):
        pb.read_at2(garbled)


def test_two_column_record_units(tmp_path):
    path = tmp_path / "motion.txt"
    path.write_text("# time (s), acceleration (g)\n0.0, 0.1\n0.01, -0.2\n0.02, 0.05\n")
    r = pb.read_two_column(path, "g")
    np.testing.assert_allclose(r.acceleration, np.array([0.1, -0.2, 0.05]) * 9.80665)
    assert r.time_step == pytest.approx(0.01)
    np.testing.assert_allclose(pb.read_two_column(path, "cm/s^2").acceleration, [0.001, -0.002, 0.0005])
    with pytest.raises(ValueError, match=r"motion.txt' units: expected one of 'g', 'm/s2'.*got 'm/s/s'"):
        pb.read_two_column(path, "m/s/s")
    with pytest.raises(ValueError, match="a two-column file needs units"):
        pb.read_record(path)
    uneven = tmp_path / "uneven.txt"
    uneven.write_text("0 1\n0.01 2\n0.03 3\n")
    with pytest.raises(ValueError, match="times must be uniformly spaced"):
        pb.read_two_column(uneven, "m/s^2")


def test_record_process_keeps_the_records_energy_in_the_band():
    """∫₀^∞e² dt · ∫_band G df = the record's energy inside the band (Parseval), and the fitted
    envelope's ∫₀ᵗe² follows the Husid curve to 0.115 everywhere (measured 0.110: a quarter of El
    Centro's Arias intensity arrives in a burst before 2.4 s, half by 4.9 s, 95 % by 25.5 s, which
    no single rise-hold-decay follows; the difference of exponentials fits no better, 0.111)."""
    r = pb.read_at2(EL_CENTRO)
    spectrum, envelope = pb.record_excitation(r, [0.0, 10.0])
    t = r.times
    e2 = np.asarray(envelope(t)) ** 2
    model = np.concatenate([[0], np.cumsum(0.5 * (e2[1:] + e2[:-1]) * r.time_step)])
    a = np.fft.rfft(r.acceleration)
    f = np.fft.rfftfreq(r.acceleration.size, r.time_step)
    keep = f <= 10.0
    band_energy = np.sum(np.where(f[keep] > 0, 2.0, 1.0) * np.abs(a[keep]) ** 2) * r.time_step / r.acceleration.size
    area = np.trapezoid(np.asarray(spectrum.values), np.asarray(spectrum.frequencies))
    np.testing.assert_allclose(float(envelope.energy()) * area, band_energy, rtol=1e-12)
    husid = pb.arias_intensity(r) / pb.arias_intensity(r)[-1]
    assert np.max(np.abs(model / model[-1] - husid)) < 0.115


# -- input power -------------------------------------------------------------------------------
def _kt_shape(f, fg=2.5, z=0.6):
    r2 = (f / fg) ** 2
    return (1 + 4 * z * z * r2) / ((1 - r2) ** 2 + 4 * z * z * r2)


def _cp_shape(f):
    r2 = (f / 0.25) ** 2
    return _kt_shape(f) * r2 * r2 / ((1 - r2) ** 2 + 4 * 0.36 * r2)


TABLE = ([0.0, 0.3, 0.6, 1.2, 8.0], [0.02, 0.1, 0.3, 0.05, 0.0])
SHAPES = {  # the closed forms written out again, in NumPy: the reference owes nothing to the code
    "white": (pb.WhiteNoise(), lambda f: 1.0, ()),
    "kanai-tajimi": (KT, _kt_shape, (2.5,)),
    "clough-penzien": (CP, _cp_shape, (0.25, 2.5)),
    "table": (pb.TableSpectrum(*TABLE), lambda f: float(np.interp(f, *TABLE, left=0.0, right=0.0)), tuple(TABLE[0])),
}


def _exact_power(scene, r, shape, breaks):
    """cᵣ∫_band G ω²|Hᵣ|² df by SciPy's adaptive quad."""
    m, k, eta = (float(np.asarray(x)[r]) for x in (scene.mass, scene.stiffness, scene.loss_factor))
    w0 = math.sqrt(k / m)
    c = eta * k / w0
    lo, hi = (float(x) for x in scene.band)
    g0 = float(scene.psd)

    def integrand(f):
        w = 2 * math.pi * f
        return c * g0 * shape(f) * w * w / ((w0 * w0 - w * w) ** 2 + (w * c / m) ** 2)

    points = [w0 / (2 * math.pi) * (1 + s * eta / 2) for s in (-1, 0, 1)] + list(breaks)
    return quad(integrand, lo, hi, points=[p for p in points if lo < p < hi], limit=800, epsabs=0, epsrel=1e-11)[0]


@pytest.mark.parametrize("kind", ["white", "kanai-tajimi", "clough-penzien", "table"])
def test_stationary_input_power_is_the_exact_integral(kind):
    spectrum, shape, breaks = SHAPES[kind]
    scene = _quiet(REF, spectrum=spectrum, band=[0.0, 10.0], loss_factor=[0.02, 0.1, 0.2, 0.3, 0.05])
    p = np.asarray(pb.stationary_input_power(scene))
    exact = np.array([_exact_power(scene, r, shape, breaks) for r in range(scene.n)])
    np.testing.assert_allclose(p, exact, rtol=1e-7)


def test_white_noise_input_power_is_eq2_and_its_band_tail():
    """Eq. (2) stays the paper model's white-noise input (bitwise: mG/4 in the band); the exact
    integral over [0, 5] Hz is below it by the tail beyond f_hi, 0.6–0.8 % on the reference."""
    model = pb.PowerBalance(REF)
    assert np.all(np.asarray(model.input_power()) == 0.025)
    exact = np.asarray(pb.stationary_input_power(REF))
    assert np.all((0.992 < exact / 0.025) & (exact / 0.025 < 0.995))
    wide = _quiet(REF, band=[0.0, 2000.0])
    np.testing.assert_allclose(np.asarray(pb.stationary_input_power(wide)), 0.025, rtol=2e-4)


def test_kanai_tajimi_preset_matches_the_references_input_power():
    scene = pb.preset("kanai_tajimi")
    p = np.asarray(pb.PowerBalance(scene).input_power())
    np.testing.assert_allclose(p[0], 0.025, rtol=1e-5)
    np.testing.assert_allclose(p, np.asarray(pb.stationary_input_power(scene)), rtol=1e-15)


# -- the direct simulator's ground motion ------------------------------------------------------
def test_direct_amplitudes_carry_the_spectrums_variance():
    """Σⱼ Aⱼ²/2 = ∫_band G df, to the midpoint rule's O(Δf²) (every realisation's variance with
    fixed amplitudes, the mean variance with Gaussian ones)."""
    scene = _quiet(REF, spectrum=KT, band=[0.0, 10.0])
    length, dt = 1 << 14, 0.005
    a = np.asarray(band_amplitudes(scene.psd, scene.band, length, dt, scene.spectrum))
    exact = float(scene.psd) * quad(lambda f: float(KT.shape(f)), 0.0, 10.0, points=[2.5])[0]
    np.testing.assert_allclose(np.sum(a**2) / 2, exact, rtol=1e-5)


def test_record_coefficients_reproduce_the_record():
    """On the record's own grid, with the band up to its Nyquist frequency, the delayed series of
    base 0 is the record itself (to round-off) and zero after its end."""
    r = pb.read_at2(EL_CENTRO)
    steps = r.acceleration.size + 200
    length = record_length(steps, r.time_step, 0.0, r.duration)
    c = record_coefficients(r, [0.0, r.nyquist], length, r.time_step)
    a = _series(0.5 * length * c[None, :], length)[0, : steps + 1]
    np.testing.assert_allclose(a[: r.acceleration.size], r.acceleration, atol=1e-12 * r.peak)
    assert np.max(np.abs(a[r.acceleration.size :])) < 1e-12 * r.peak


# -- scene files -------------------------------------------------------------------------------
BASE = """
[oscillators]
mass = 1.0
stiffness = [10.0, 14.0]
loss_factor = 0.1
[contacts]
gap = 0.1
stiffness = 100.0
loss_factor = 1.0
"""


def _scene_file(tmp_path, excitation: str):
    path = tmp_path / "scene.toml"
    path.write_text(BASE + "[excitation]\nwave_speed = 1.0\n" + excitation)
    return pb.load_scene(path)


def test_scene_file_spectrum_envelope_and_record(tmp_path):
    s = _scene_file(tmp_path, 'psd = 0.1\nband = [0.0, 10.0]\nspectrum = "clough-penzien"\nground_frequency = 2.5\n'
                    'ground_damping = 0.6\nhigh_pass_frequency = 0.25\nhigh_pass_damping = 0.6\n'
                    '[excitation.envelope]\nshape = "exponentials"\ndecay_rate = 0.25\nrise_rate = 1.5\n')
    assert isinstance(s.spectrum, pb.CloughPenzien) and float(s.spectrum.high_pass_frequency) == 0.25
    assert isinstance(s.envelope, pb.DifferenceOfExponentials) and float(s.envelope.rise_rate) == 1.5
    (tmp_path / "elCentro.AT2").write_text(EL_CENTRO.read_text())
    r = _scene_file(tmp_path, 'record = "elCentro.AT2"\nband = [0.0, 10.0]\n')
    assert r.record.acceleration.size == 1559 and isinstance(r.spectrum, pb.TableSpectrum)
    assert isinstance(r.envelope, pb.RiseHoldDecay) and float(r.psd) == 1.0


@pytest.mark.parametrize(
    "excitation, message",
    [
        ('psd = 0.1\nband = [0.0, 10.0]\nspectrum = "kanai_tajimi"\n', "spectrum: expected one of 'white', 'kanai-tajimi'"),
        ('psd = 0.1\nband = [0.0, 10.0]\nspectrum = "kanai-tajimi"\nground_frequency = 2.5\n', r"\[excitation\] ground_damping: missing"),
        ('psd = 0.1\nband = [0.0, 10.0]\nground_frequency = 2.5\n', r"ground_frequency: not a parameter of spectrum = 'white'"),
        ('psd = 0.1\nband = [0.0, 10.0]\nspectra = "white"\n', r"\[excitation\]: unknown key\(s\) \['spectra'\]"),
        ('psd = 0.1\nband = [0.0, 10.0]\n[excitation.envelope]\nshape = "jennings"\n', "shape: expected one of 'stationary'"),
        ('psd = 0.1\nband = [0.0, 10.0]\n[excitation.envelope]\nshape = "rise-hold-decay"\nrise = 1.0\nhold = 2.0\ndecay = 3.0\nlength = 4\n',
         r"unknown key\(s\) \['length'\]"),
        ('psd = 0.1\nband = [0.0, 10.0]\n[excitation.envelope]\nshape = "rise-hold-decay"\nrise = -1.0\nhold = 2.0\ndecay = 3.0\n',
         "rise-hold-decay rise: must be finite and > 0, got -1.0"),
        ('record = "missing.AT2"\nband = [0.0, 10.0]\n', "missing.AT2': No such file"),
        ('psd = 0.1\nband = [0.0, 10.0]\nunits = "g"\n', "units: only with a record"),
    ],
)
def test_scene_file_rejects_bad_excitation(tmp_path, excitation, message):
    with pytest.raises(ValueError, match=message):
        _scene_file(tmp_path, excitation)


def test_record_band_above_nyquist_is_refused(tmp_path):
    (tmp_path / "elCentro.AT2").write_text(EL_CENTRO.read_text())
    with pytest.raises(ValueError, match="band: f_hi = 30 Hz lies above the record's Nyquist frequency 25 Hz"):
        _scene_file(tmp_path, 'record = "elCentro.AT2"\nband = [0.0, 30.0]\n')


@pytest.mark.parametrize(
    "base, kwargs, message",
    [
        ("reference", dict(ground_frequency=[1.0]), "ground_frequency: the base scene's spectrum \\(white\\) has no such parameter"),
        ("kanai_tajimi", dict(hold=[1.0]), "hold: the base scene's envelope \\(stationary\\) has no such parameter; "
                                           "its excitation's parameters: ground_frequency, ground_damping"),
        ("kanai_tajimi", dict(ground_frequency=[2.0, -1.0]),
         "ground_frequency\\[1\\] of the sweep: kanai-tajimi ground_frequency: must be finite and > 0, got -1.0"),
        ("kanai_tajimi", dict(ground_damping=[[0.5]]), "ground_damping: expected a non-empty flat list"),
        ("kanai_tajimi", dict(gap_frequency=[1.0]), "gap_frequency: not a scene field to sweep; .* or the excitation's "
                                                    "ground_frequency, ground_damping"),
        ("el_centro", dict(rise=[1.0]), "rise: the base scene 'el_centro' takes a record"),
        ("exponentials", dict(rise_rate=[0.1, 3.0]),
         "rise_rate\\[0\\] of the sweep: exponentials rise_rate: must exceed decay_rate = 0.2, got 0.1"),
        # each value valid beside the base's other rate, one combination of the grid not
        ("exponentials", dict(decay_rate=[0.2, 0.9], rise_rate=[0.5, 1.0]),
         "rise_rate of the sweep: exponentials rise_rate: must exceed decay_rate = 0.9, got 0.5"),
    ],
)
def test_sweep_of_the_excitation_refuses_bad_axes_by_name(base, kwargs, message):
    """A sweep varies the parameters of the base scene's spectrum and envelope like scene fields;
    an axis the excitation does not have, a value its constructor refuses, or a record's fitted
    excitation are refused before anything is compiled."""
    scene = pb.preset(base) if base != "exponentials" else pb.preset("kanai_tajimi").replace(
        envelope=pb.DifferenceOfExponentials(0.2, 1.0))
    with pytest.raises(ValueError, match=message):
        pb.sweep(scene, 1.0, **kwargs)


def test_envelope_multiplies_each_bases_record_at_its_delay():
    """a_r(t) = e(t − τᵣ)·x_r(t): the modulated realisation is the stationary one of the same key
    times the envelope at each base's delay."""
    from powerbalance._direct._ground_motion import arrival_delays, sample_base_motion

    envelope = pb.RiseHoldDecay(1.0, 2.0, 3.0)
    stationary = _quiet(REF, spectrum=KT, band=[0.0, 10.0])
    modulated = _quiet(stationary, envelope=envelope)
    steps, dt = 1200, 0.005
    length = record_length(steps, dt, float(np.max(arrival_delays(REF))))
    x = sample_base_motion(stationary, dt, steps, 0, [3], length)[0][0, :, : steps + 1].T
    a = sample_base_motion(modulated, dt, steps, 0, [3], length)[0][0, :, : steps + 1].T
    t = np.arange(steps + 1) * dt
    e = np.asarray(envelope(t[:, None] - np.asarray(arrival_delays(REF))[None, :]))
    np.testing.assert_allclose(a, e * x, rtol=1e-15, atol=0)
    assert np.all(a[: int(0.1 / dt), 1:] == 0)  # the wave reaches base r at τᵣ = 0.1 r s


PAIR = pb.Scene(mass=1.0, stiffness=[10.0, 14.0], loss_factor=0.1, gap=0.1, contact_stiffness=100.0,
                contact_loss_factor=1.0, psd=0.0914, band=[0.0, 10.0], wave_speed=1.0, spectrum=KT,
                envelope=pb.RiseHoldDecay(1.0, 1.5, 2.0), name="modulated pair")


T1 = 6.0


def _envelope_input(scene, t1):
    """Pᵣ ∫₀^{t1−τᵣ} e² ds, with ∫₀^T e² = t_r/5 + t_h + (t_d/2)(1 − e^{−2(T − t_r − t_h)/t_d}) past
    the hold (t_r = 1, t_h = 1.5, t_d = 2), Pᵣ the exact stationary input power."""
    tail = t1 - np.asarray([0.0, 0.1]) - 2.5
    return np.asarray(pb.stationary_input_power(scene)) * (1.0 / 5 + 1.5 + 1.0 * (1 - np.exp(-2 * tail / 2.0)))


@pytest.fixture(scope="module")
def modulated():
    """The paper model (Tsit5: the cheapest compile) against a small direct ensemble of the
    modulated pair (histories kept)."""
    return pb.validate(PAIR, T1, realizations=4, progress=False, solver="tsit5")


@pytest.mark.slow  # 17.9 s of the default run (5:04 on a clean clone): the paper model's twin stays there (next but one)
def test_modulated_input_work_is_the_envelope_integral_moments():
    """Both models take the same input under an envelope, Pᵣ∫e² to the solver's tolerance: the
    moments model here, the paper model in the next test."""
    r = pb.simulate(PAIR, T1, model="moments", n_save=2)
    np.testing.assert_allclose(np.asarray(r.input_work[-1]), _envelope_input(PAIR, T1), rtol=1e-6)


def test_modulated_input_work_is_the_envelope_integral_paper():
    """The paper model's input under the envelope, Pᵣ∫e² (Tsit5: the cheapest compile)."""
    r = pb.simulate(PAIR, T1, solver="tsit5", n_save=2)
    np.testing.assert_allclose(np.asarray(r.input_work[-1]), _envelope_input(PAIR, T1), rtol=1e-6)


@pytest.mark.slow  # its fixture, a direct ensemble and a validation of their own: 27.5 s of the default run (6:02)
def test_modulated_validation_keeps_histories_and_plots(modulated, tmp_path):
    v = modulated
    np.testing.assert_allclose(np.asarray(v.result.input_work[-1]), _envelope_input(PAIR, T1), rtol=1e-6)
    h = v.direct.work_history
    assert h["collision"].shape == (4, v.direct.ts.shape[0], 1) and np.all(np.asarray(h["input"][:, 0]) == 0)
    np.testing.assert_array_equal(np.asarray(h["collision"][:, -1]), np.asarray(v.direct.collision_work))
    np.testing.assert_array_equal(np.asarray(h["internal"][:, -1]), np.asarray(v.direct.internal_work))
    path = pb.plot_history(v, tmp_path / "history.png")
    assert path.stat().st_size > 10_000
    with pytest.raises(ValueError, match="direct: its ensemble ends at 6 s, not at t1 = 5 s"):
        pb.validate(PAIR, 5.0, direct=v.direct)


@pytest.mark.slow  # 14.3 s, a direct ensemble of its own (the default run measured 5:33-5:43 in .ci/run with it)
def test_direct_mean_input_under_kanai_tajimi():
    """The direct ensemble's mean input power W_in(t1)/t1 out of contact against the exact
    stationary integral: within its own 95 % interval plus 2 % (the input power reaches its
    stationary value within the ground motion's correlation time, ≈ 1/(ζ_g ω_g) = 0.1 s; the
    benchmark measures 1000 realisations to the 3 % target)."""
    scene = _quiet(PAIR, envelope=pb.Stationary(), gap=100.0)
    t1 = 15.0
    d = pb.simulate_direct(scene, t1, realizations=200, progress=False)
    mean, ci = pb.mean_and_ci(np.asarray(d.input_work) / t1)
    exact = np.asarray(pb.stationary_input_power(scene))
    assert np.all(np.abs(np.asarray(mean) - exact) <= np.asarray(ci) + 0.02 * exact), (mean, ci, exact)
