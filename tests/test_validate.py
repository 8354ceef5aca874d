"""The comparison of the power balance with direct time histories (powerbalance.validate)."""

import functools
import json

import numpy as np
import pytest

import powerbalance as pb

REF = pb.preset("reference")
R, T1 = 40, 20.0


@functools.lru_cache(maxsize=None)
def validated(name="reference", realizations=R, t1=T1):
    return pb.validate(pb.preset(name), t1, realizations, seed=3, progress=False)


def test_model_column_is_the_power_balance_at_t1():
    v = validated()
    r = pb.simulate(REF, v.t1, ts=np.asarray(v.direct.ts))
    np.testing.assert_allclose(v.work["collision_work"].model, np.asarray(r.collision_work[-1]), rtol=1e-12)
    np.testing.assert_allclose(v.work["internal_work"].model, np.asarray(r.internal_work[-1]), rtol=1e-12)
    assert v.work["total_collision_work"].model[0] == pytest.approx(float(r.total_collision_work[-1]), rel=1e-12)


def test_direct_column_is_the_ensemble_mean_with_its_interval():
    v = validated()
    w = np.asarray(v.direct.collision_work)
    assert w.shape == (R, REF.n - 1)
    c = v.work["collision_work"]
    np.testing.assert_allclose(c.mean, w.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(c.ci, 1.959963984540054 * w.std(axis=0, ddof=1) / np.sqrt(R), rtol=1e-9)
    np.testing.assert_allclose(c.ratio, c.model / c.mean, rtol=1e-12)
    total = v.work["total_collision_work"]
    assert total.mean[0] == pytest.approx(w.sum(axis=1).mean(), rel=1e-12)
    assert v.books_defect < 1e-12


def test_the_ensemble_is_a_gaussian_process_by_default():
    """validate's ensemble takes the direct simulator's default draw, and says which."""
    v = validated()
    assert v.direct.amplitudes == "gaussian" and v.summary()["amplitudes"] == "gaussian"


def test_a_draw_that_contradicts_the_given_ensemble_is_refused():
    v = validated()
    with pytest.raises(ValueError, match="amplitudes: 'fixed', but the ensemble given as direct was drawn with 'gaussian'"):
        pb.validate(REF, v.t1, direct=v.direct, amplitudes="fixed", progress=False)
    with pytest.raises(ValueError, match="amplitudes: expected one of"):
        pb.validate(REF, v.t1, direct=v.direct, amplitudes="rayleigh", progress=False)


def test_steady_collision_power_is_the_second_half():
    """Direct: the late part of W_c over t1/2. The work into a contact up to any time is its
    dashpot's loss (the no-tension cut only adds to it) plus ½k_cδ₊² held in its spring, so the
    late part cannot exceed the whole run's W_c, and it is at least −½k_cδ₊(t1/2)²: a contact in
    progress (δ > 0) at t1/2 may give its spring's energy back after it (one realisation of these
    40 × 4 pairs: −5.3e-5 J, where its spring held 8.9e-4 J). δ₊² taken at its largest over the
    saved times within 0.05 s of t1/2 (the split is at a step, the saves every few)."""
    v = validated()
    late = np.asarray(v.direct.contacts.late_collision_work)
    total = np.asarray(v.direct.collision_work)
    assert np.all(late <= total + 1e-15)
    ts, u = np.asarray(v.direct.ts), np.asarray(v.direct.displacement)  # relative displacements (R, T, n)
    near = np.abs(ts - 0.5 * v.t1) <= 0.05 + 1e-9
    delta = u[:, near, :-1] - u[:, near, 1:] - np.asarray(v.scene.gap)
    held = 0.5 * np.asarray(v.scene.contact_stiffness) * np.max(np.maximum(delta, 0.0), axis=1) ** 2
    assert np.all(late >= -held - 1e-15)
    np.testing.assert_allclose(v.steady["collision_power"].mean, (late / (0.5 * v.t1)).mean(axis=0), rtol=1e-12)


def _fake(work, model, key="total_collision_work"):
    samples = np.asarray(work, float)
    mean, ci = pb.mean_and_ci(samples)
    c = pb.Comparison("w", "J", np.atleast_1d(mean), np.atleast_1d(ci), np.atleast_1d(model), samples)
    return type("V", (), {"work": {key: c}})()


def test_trend_pairs_realisations_and_reports_no_change():
    rng = np.random.default_rng(0)
    x = 1.0 + 0.2 * rng.standard_normal(400)
    y_paired = 0.9 * x + 0.01 * rng.standard_normal(400)  # the same realisations, 10% less
    t = pb.trend(_fake(x, 2.0), _fake(y_paired, 1.0))
    assert t["direct_ratio"] == pytest.approx(y_paired.mean() / x.mean(), rel=1e-12)
    assert t["model_ratio"] == pytest.approx(0.5)
    assert t["same_direction"] is True
    # Paired, the interval is set by the 1% noise, not by the 20% spread of the realisations.
    assert t["direct_ci95"] < 0.005
    independent = pb.trend(_fake(x, 2.0), _fake(y_paired[:399], 1.0))
    assert independent["direct_ci95"] > 5 * t["direct_ci95"]
    # A change inside the direct interval is no change: the direction is undetermined.
    flat = pb.trend(_fake(x, 1.0), _fake(x + 0.05 * rng.standard_normal(400), 3.0))
    assert abs(flat["direct_ratio"] - 1) < flat["direct_ci95"] and flat["same_direction"] is None
    with pytest.raises(ValueError, match="key"):
        pb.trend(_fake(x, 1.0, "collision_work"), _fake(x, 1.0, "collision_work"), "collision_work")


def test_rice_rate_of_a_gaussian_process_counts_its_crossings():
    """The diagnostic's Rice rate against up-crossings counted on a synthetic Gaussian x."""
    from powerbalance._analysis._validate import _difference_motion

    rng = np.random.default_rng(1)
    t = np.arange(0, 400.0, 0.01)
    f = rng.uniform(0.3, 0.8, 300)
    phase = rng.uniform(0, 2 * np.pi, 300)
    amp = 0.1 / np.sqrt(150)  # σ_x = 0.1 m
    x = (amp * np.cos(2 * np.pi * f[:, None] * t + phase[:, None])).sum(axis=0)
    v = (-amp * 2 * np.pi * f[:, None] * np.sin(2 * np.pi * f[:, None] * t + phase[:, None])).sum(axis=0)
    u = np.stack([x, np.zeros_like(x)], axis=-1)[None]  # one realisation, two oscillators
    w = np.stack([v, np.zeros_like(v)], axis=-1)[None]
    gap = 0.15
    fake = type("D", (), {"displacement": u, "velocity": w, "scene": type("S", (), {"gap": np.array([gap])})()})()
    _, _, rice = _difference_motion(fake, np.ones(t.size, bool))
    counted = np.sum((x[:-1] <= gap) & (x[1:] > gap)) / t[-1]
    assert rice[0] == pytest.approx(counted, rel=0.15)


def test_summary_is_plain_json():
    s = json.loads(json.dumps(validated().summary()))
    assert s["realizations"] == R and len(s["work"]["collision_work"]["direct_mean"]) == REF.n - 1
    assert set(s["diagnostics"]) >= {"rate", "impact", "restitution", "transfer", "duration"}


def test_bad_input():
    with pytest.raises(TypeError, match="scene"):
        pb.validate("reference")
    single = pb.Scene(mass=1.0, stiffness=10.0, loss_factor=0.1, gap=[], contact_stiffness=[], contact_loss_factor=[],
                      psd=0.1, band=[0.0, 5.0], wave_speed=1.0, n=1)
    with pytest.raises(ValueError, match="n >= 2"):
        pb.validate(single, 5.0, 2)
    with pytest.raises(ValueError, match="realizations"):
        pb.validate(REF, 5.0, 0)


@pytest.mark.slow
def test_gap_trend_of_section_5_2_agrees_with_direct():
    """§5.2 (gap 0.1 → 0.01 m): the power balance's collision work falls by 0.80×, the direct
    ensemble's by 0.81 ± 0.02× (1000 runs, 60 s): same direction, and the same size within 10%."""
    a, b = validated("reference", 300, 60.0), validated("narrow_gap", 300, 60.0)
    t = pb.trend(a, b)
    assert t["direct_ratio"] < 1 and t["model_ratio"] < 1
    assert abs(t["model_ratio"] / t["direct_ratio"] - 1) < 0.1 and t["same_direction"] is True


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="measured (1000 runs, 60 s): the power balance's collision work is 4.8x the "
                   "direct ensemble's on the reference (4.8-17x on the presets); its collision rate (eq. 1: about one "
                   "per cycle of the pair's motion) is 4-12x the direct rate")
def test_power_balance_collision_work_within_25_percent_of_direct():
    v = validated("reference", 300, 60.0)
    assert abs(v.work["total_collision_work"].ratio[0] - 1) < 0.25


def test_progress_goes_on_after_the_ensemble(capsys):
    """After the direct ensemble's bar reaches 100 %, the power balance's compile, timed solve and
    statistics still show as stages (they took seconds with no feedback)."""
    pb.validate(REF, T1, R, seed=3, progress=True)
    err = capsys.readouterr().err
    assert "power balance (compile)" in err and "statistics" in err
