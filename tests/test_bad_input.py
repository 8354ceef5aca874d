"""The bad inputs that once slipped through (issue: 108 tried through the CLI): each now gets a
one-line refusal naming the parameter and the value, before anything is traced or allocated."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import powerbalance as pb
from powerbalance._cli import main

REF_TOML = (pb.__file__.rsplit("/", 1)[0] + "/scenes/reference.toml")


def refused(argv, capsys, *fragments):
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("powerbalance:") and err.count("\n") == 0, err
    for f in fragments:
        assert f in err, (f, err)
    return err


def _scene_file(tmp_path, text, name="scene.toml", bom=False):
    path = tmp_path / name
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return str(path)


def _reference_text():
    return open(REF_TOML, encoding="utf-8").read()


def test_design_t1_zero(capsys):
    refused(["design", "--t1", "0"], capsys, "t1", "0")


def test_sensitivity_on_a_single_oscillator(tmp_path, capsys):
    text = """name = "single"
[oscillators]
mass = [1.0]
stiffness = [10.0]
loss_factor = [0.1]
[contacts]
gap = []
stiffness = []
loss_factor = []
[excitation]
psd = 0.1
band = [0.0, 5.0]
wave_speed = 1.0
"""
    refused(["sensitivity", _scene_file(tmp_path, text)], capsys, "n = 1")


def test_validate_band_up_to_a_megahertz_is_refused_up_front(tmp_path, capsys):
    path = _scene_file(tmp_path, _reference_text().replace("band = [0.0, 5.0]", "band = [0.0, 1000000.0]"))
    refused(["validate", path, "--realizations", "4"], capsys, "memory")


def test_run_a_million_oscillators_is_refused_up_front():
    with pytest.raises(ValueError, match="n = 1000000 oscillators .* memory"):
        pb.simulate(pb.Scene(mass=1.0, stiffness=10.0, loss_factor=0.1, gap=0.1, contact_stiffness=100.0,
                             contact_loss_factor=1.0, psd=0.1, band=[0.0, 5.0], wave_speed=1.0, n=1_000_000), 12.0)


def test_refinement_with_an_adaptive_solver(capsys):
    refused(["run", "--refinement", "4"], capsys, "refinement", "paper")


def test_max_steps_with_a_scipy_solver(capsys):
    refused(["run", "--solver", "scipy-RK45", "--max-steps", "100"], capsys, "--max-steps", "scipy-RK45")


def test_text_inside_a_numeric_list(tmp_path, capsys):
    path = _scene_file(tmp_path, _reference_text().replace("[10.0, 14.0, 12.0, 10.0, 14.0]", '[10.0, "14", 12.0, 10.0, 14.0]'))
    refused(["run", path], capsys, "stiffness", "'14'")
    with pytest.raises(ValueError, match="mass"):
        pb.Scene(mass=[1.0, "2"], stiffness=10.0, loss_factor=0.1, gap=0.1, contact_stiffness=100.0,
                 contact_loss_factor=1.0, psd=0.1, band=[0.0, 5.0], wave_speed=1.0)


@pytest.mark.parametrize("argv, fragment", [(["--realizations", "1"], "realizations"), (["--t1", "0.001"], "t1")])
def test_validate_statistics_need_more(argv, fragment, capsys, recwarn):
    refused(["validate", *argv], capsys, fragment)
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_huge_mass_is_refused_without_overflow_warnings(tmp_path, capsys, recwarn):
    path = _scene_file(tmp_path, _reference_text().replace("mass = 1.0", "mass = 1e308"))
    refused(["run", path], capsys, "mass", "1e+308")
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]


def test_a_byte_order_mark_is_accepted(tmp_path):
    """A scene file an editor saved with a byte-order mark reads as the same scene (a parsing
    matter: no solve needed)."""
    path = _scene_file(tmp_path, _reference_text(), bom=True)
    assert pb.load_scene(path).to_dict()["oscillators"] == pb.preset("reference").to_dict()["oscillators"]
    assert pb.load_scene(path).to_dict()["excitation"] == pb.preset("reference").to_dict()["excitation"]


def test_a_failing_scipy_radau_solve_is_a_solve_error():
    with pytest.raises(pb.SolveError, match="scipy-Radau"):
        pb.simulate(pb.preset("reference"), 12.0, solver="scipy-Radau", rtol=1e-14, atol=1e-300)


def test_a_cvode_failure_prints_nothing_but_the_error(capfd):
    pytest.importorskip("sksundae")
    with pytest.raises(pb.SolveError, match="CVODE BDF stopped"):
        pb.simulate(pb.preset("reference"), 12.0, solver="cvode-BDF", n_save=2, max_steps=10)
    out, err = capfd.readouterr()
    assert "cvHandleFailure" not in out + err and "[CVODE" not in out + err


def test_validity_warning_points_at_the_callers_line():
    with pytest.warns(pb.ValidityWarning) as seen:
        pb.preset("reference").replace(stiffness=[10.0, 50.0, 10.0, 50.0, 10.0])
    assert all(w.filename == __file__ for w in seen if issubclass(w.category, pb.ValidityWarning))


def test_regularisation_builds_inside_jit_and_vmap():
    @jax.jit
    def widths(w):
        return pb.Regularisation(phase_width=w).phase_width * 2

    assert float(widths(1e-3)) == 2e-3
    out = jax.vmap(lambda w: pb.Regularisation(onset_width=w).onset_width)(jnp.array([1e-3, 2e-3]))
    np.testing.assert_allclose(out, [1e-3, 2e-3])
    with pytest.raises(ValueError, match="phase_width: must be > 0 and finite, got -1"):
        pb.Regularisation(phase_width=-1.0)
