import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import powerbalance as pb

REF_TOML = """
name = "reference"
[oscillators]
mass = 1.0
stiffness = [10.0, 14.0, 12.0, 10.0, 14.0]
loss_factor = 0.1
[contacts]
gap = 0.1
stiffness = 100.0
loss_factor = 1.0
[excitation]
psd = 0.1
band = [0.0, 5.0]
wave_speed = 1.0
"""


def kwargs(**over):
    base = dict(mass=1.0, stiffness=[10.0, 14.0, 12.0], loss_factor=0.1, gap=0.1, contact_stiffness=100.0,
                contact_loss_factor=1.0, psd=0.1, band=[0.0, 5.0], wave_speed=1.0)
    base.update(over)
    return base


def test_broadcast_and_shapes():
    s = pb.Scene(**kwargs())
    assert s.n == 3
    assert s.mass.shape == (3,) and s.gap.shape == (2,)
    assert s.mass.dtype == jnp.float64
    np.testing.assert_array_equal(s.contact_stiffness, [100.0, 100.0])


def test_n_from_keyword_when_all_scalars():
    s = pb.Scene(**kwargs(stiffness=10.0), n=4)
    assert s.n == 4 and s.gap.shape == (3,)
    with pytest.raises(ValueError, match="n"):
        pb.Scene(**kwargs(stiffness=10.0))


def test_one_and_two_oscillators_are_valid():
    one = pb.Scene(**kwargs(stiffness=[10.0], gap=[], contact_stiffness=[], contact_loss_factor=[]))
    assert one.n == 1 and one.gap.shape == (0,)
    assert pb.Scene(**kwargs(stiffness=[10.0, 12.0])).n == 2
    assert pb.Scene(**kwargs(stiffness=10.0), n=1).gap.shape == (0,)


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("mass", [1.0, 0.0, 1.0], r"mass\[1\]: must be > 0, got 0.0"),
        ("stiffness", [10.0, -1.0, 3.0], r"stiffness\[1\]"),
        ("loss_factor", -0.1, r"loss_factor\[0\]: must be >= 0"),
        ("gap", 0.0, r"gap\[0\]: must be > 0"),
        ("contact_stiffness", [1.0, -5.0], r"contact_stiffness\[1\]"),
        ("contact_loss_factor", -1.0, r"contact_loss_factor"),
        ("psd", -0.1, r"psd"),
        ("wave_speed", 0.0, r"wave_speed"),
        ("band", [5.0, 1.0], r"band"),
        ("band", [-1.0, 1.0], r"band"),
        ("mass", float("nan"), r"mass: must be finite"),
        ("psd", float("inf"), r"psd: must be finite"),
        ("stiffness", [10.0, 14.0], None),  # fixes n = 2; then the others broadcast
        ("gap", [0.1, 0.1, 0.1], r"gap: expected a scalar or a list of 2"),
    ],
)
def test_validation_names_field_and_value(field, value, match):
    if match is None:
        assert pb.Scene(**kwargs(**{field: value})).n == 2
        return
    with pytest.raises(ValueError, match=match):
        pb.Scene(**kwargs(**{field: value}))


def test_bad_n():
    with pytest.raises(ValueError, match="n: .* got 0"):
        pb.Scene(**kwargs(stiffness=10.0), n=0)


def test_validity_warnings():
    with pytest.warns(pb.ValidityWarning, match="frequency ratio"):
        pb.Scene(**kwargs(stiffness=[10.0, 50.0, 12.0], mass=1.0))
    with pytest.warns(pb.ValidityWarning, match=r"\|mu\|"):
        pb.Scene(**kwargs(mass=[1.0, 3.0, 3.0], stiffness=[10.0, 30.0, 30.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pb.preset("reference")


def test_replace_broadcasts_and_validates():
    s = pb.preset("reference").replace(gap=0.01)
    np.testing.assert_array_equal(s.gap, [0.01] * 4)
    assert s.name == "reference"
    with pytest.raises(ValueError, match="gap"):
        s.replace(gap=-1.0)
    with pytest.raises(ValueError, match="unknown scene field"):
        s.replace(gapp=0.1)


def test_presets_match_paper_section_5():
    ref = pb.preset("reference")
    np.testing.assert_array_equal(ref.stiffness, [10, 14, 12, 10, 14])
    assert float(ref.gap[0]) == 0.1 and float(ref.contact_stiffness[0]) == 100 and float(ref.psd) == 0.1
    assert float(pb.preset("narrow_gap").gap[0]) == 0.01
    soft = pb.preset("soft_contact")
    assert float(soft.gap[0]) == 0.01 and float(soft.contact_stiffness[0]) == 20.0
    low = pb.preset("low_contact_damping")
    assert float(low.contact_stiffness[0]) == 20.0 and float(low.contact_loss_factor[0]) == 0.1
    with pytest.raises(ValueError, match="unknown name 'nope'"):
        pb.preset("nope")


def test_toml_round_trip(tmp_path):
    f = tmp_path / "ref.toml"
    f.write_text(REF_TOML)
    s = pb.load_scene(f)
    ref = pb.preset("reference")
    for field in ("mass", "stiffness", "loss_factor", "gap", "contact_stiffness", "contact_loss_factor", "band"):
        np.testing.assert_array_equal(getattr(s, field), getattr(ref, field))


@pytest.mark.parametrize(
    "edit,match",
    [
        (("gap = 0.1", "gapp = 0.1"), r"\[contacts\]: unknown key\(s\) \['gapp'\]"),
        (("[excitation]", "[excitaton]"), r"unknown key"),
        (("psd = 0.1", ""), r"\[excitation\] psd: missing"),
        (("band = [0.0, 5.0]", "band = [5.0, 0.0]"), r"band"),
        (("mass = 1.0", 'mass = "heavy"'), r"\[oscillators\] mass"),
        (("stiffness = [10.0, 14.0, 12.0, 10.0, 14.0]", "stiffness = [10.0, 14.0"), r"invalid TOML"),
    ],
)
def test_toml_errors(tmp_path, edit, match):
    f = tmp_path / "bad.toml"
    f.write_text(REF_TOML.replace(*edit))
    with pytest.raises(ValueError, match=match):
        pb.load_scene(f)


def test_toml_n_key(tmp_path):
    f = tmp_path / "uniform.toml"
    f.write_text(REF_TOML.replace("stiffness = [10.0, 14.0, 12.0, 10.0, 14.0]", "stiffness = 10.0\nn = 3"))
    assert pb.load_scene(f).n == 3


def test_scene_is_a_pytree_for_jit_grad_vmap():
    s = pb.preset("reference")

    def threshold_sum(scene):
        return jnp.sum(pb.PowerBalance(scene).threshold)

    g = jax.grad(threshold_sum)(s)
    # dŜ₀/dΔ = k_i Δ: 5.8333·0.1 for pair 1
    assert math.isclose(float(g.gap[0]), 10 * 14 / 24 * 0.1, rel_tol=1e-12)
    assert math.isclose(float(jax.jit(threshold_sum)(s)), float(threshold_sum(s)), rel_tol=1e-14)
    gaps = jnp.array([0.05, 0.1, 0.2])
    batched = jax.vmap(lambda d: threshold_sum(s.replace(gap=d)))(gaps)
    np.testing.assert_allclose(batched, [threshold_sum(s.replace(gap=float(d))) for d in gaps], rtol=1e-13)


def test_non_numbers_and_bad_n_are_named():
    with pytest.raises(ValueError, match=r"stiffness\[0\]: expected a number, got 'a'"):
        pb.Scene(**kwargs(stiffness=["a", "b"]))
    with pytest.raises(ValueError, match="psd: expected a number"):
        pb.Scene(**kwargs(psd="x"))
    with pytest.raises(ValueError, match=r"n: .*matching the per-oscillator lists \(3\), got 4"):
        pb.Scene(**kwargs(), n=4)
    with pytest.raises(ValueError, match="n: .*got 'three'"):
        pb.Scene(**kwargs(stiffness=10.0), n="three")


def test_regularisation_widths_are_checked():
    with pytest.raises(ValueError, match="phase_width"):
        pb.Regularisation(phase_width=0.0)
    with pytest.raises(ValueError, match="onset_width: 0.2 is too wide"):
        pb.Regularisation(onset_width=0.2)
