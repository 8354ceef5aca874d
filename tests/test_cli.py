import json
import subprocess
import sys

import pytest

from powerbalance._cli import main


def test_run_json_has_the_documented_keys(capsys):
    assert main(["run", "--preset", "reference", "--json", "--t1", "12"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("scene", "solver", "t1", "n", "input_work", "internal_work", "collision_work", "final_energy",
                "balance_error", "steps", "wall_time_s"):
        assert key in out
    assert out["scene"] == "reference" and out["n"] == 5 and out["t1"] == 12.0
    assert len(out["internal_work"]) == 5 and len(out["collision_work"]) == 4
    assert out["input_work"] == pytest.approx(1.5, rel=1e-12)
    closing = out["input_work"] - sum(out["final_energy"]) - sum(out["internal_work"]) - sum(out["collision_work"])
    assert abs(closing) < 1e-12 and abs(out["balance_error"]) < 1e-12


@pytest.mark.slow  # 12.8 s of the default run (6:02 on a clean clone): the moments model's own compile
def test_run_with_the_moment_model_has_the_same_keys(capsys):
    assert main(["run", "--preset", "reference", "--json", "--t1", "12"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert main(["run", "--preset", "reference", "--json", "--t1", "12", "--model", "moments"]) == 0
    moments = json.loads(capsys.readouterr().out)
    assert set(moments) == set(paper)
    assert paper["model"] == "paper" and moments["model"] == "moments" and moments["solver"].startswith("tsit5")
    closing = moments["input_work"] - sum(moments["final_energy"]) - sum(moments["internal_work"]) - sum(moments["collision_work"])
    assert abs(closing) < 1e-12 * moments["input_work"]
    assert main(["run", "--preset", "reference", "--t1", "12", "--model", "moments"]) == 0
    assert "model moments" in capsys.readouterr().out


def test_default_run_prints_a_table(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "scene reference" in out and "collision work" in out and "books closing error" in out
    assert out.count("\n") > 15


def test_paper_solver_and_plot(tmp_path, capsys):
    png = tmp_path / "figs.png"
    assert main(["run", "--preset", "narrow_gap", "--solver", "paper", "--json", "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["solver"].startswith("paper(K=1")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_scene_file(tmp_path, capsys):
    f = tmp_path / "two.toml"
    f.write_text("""name = "two"
[oscillators]
mass = 1.0
stiffness = [10.0, 14.0]
loss_factor = 0.1
[contacts]
gap = 0.05
stiffness = 100.0
loss_factor = 1.0
[excitation]
psd = 0.1
band = [0.0, 5.0]
wave_speed = 1.0
""")
    assert main(["run", str(f), "--json", "--t1", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scene"] == "two" and out["n"] == 2 and len(out["collision_work"]) == 1


@pytest.mark.parametrize(
    "argv,message",
    [
        (["run", "missing.toml"], "No such file"),
        (["run", "--preset", "nope"], "unknown name 'nope'"),
        (["run", "--t1", "-1"], "t1"),
        (["run", "--solver", "rk4"], "solver: unknown"),
        (["run", "--solver", "tsit5", "--max-steps", "5"], "solve failed: tsit5 stopped at t = "),
    ],
)
def test_errors_print_one_line_and_exit_nonzero(argv, message, capsys):
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0 and err.startswith("powerbalance:")


def test_presets_command(capsys):
    assert main(["presets"]) == 0
    out = capsys.readouterr().out
    assert [line.split()[0] for line in out.splitlines()] == [
        "reference", "narrow_gap", "soft_contact", "low_contact_damping", "kanai_tajimi", "el_centro", "rc_frames"]
    assert [line.split()[-1] for line in out.splitlines()][-3:] == ["kanai-tajimi", "elCentro", "degrading"]


def test_console_script_entry_point():
    proc = subprocess.run([sys.executable, "-m", "powerbalance", "presets"], capture_output=True, text=True)
    assert proc.returncode == 0 and "reference" in proc.stdout


@pytest.mark.slow  # 7.7 s (the default run measured 5:49–6:09 on a clean clone, over its 5 minutes): the sensitivity API's own tests stay there
def test_sensitivity_json(capsys):
    assert main(["sensitivity", "--preset", "reference", "--wrt", "gap", "--of", "total_collision_work", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["of"] == "total_collision_work" and out["wrt"] == ["gap"]
    assert len(out["jacobian"]["gap"]) == 4 and out["input_labels"]["gap"][0] == "gap[pair 1-2]"
    assert out["jacobian"]["gap"][0] == pytest.approx(-0.7939, rel=1e-3)


def test_sensitivity_table_and_errors(capsys):
    assert main(["sensitivity", "--wrt", "gap"]) == 0
    out = capsys.readouterr().out
    assert "collision_work[pair 1-2]" in out and "gap[pair 4-5]" in out
    assert main(["sensitivity", "--wrt", "gapp"]) == 1
    assert "wrt: unknown scene field 'gapp'" in capsys.readouterr().err


@pytest.mark.slow  # its own t1 = 20 s programs and a plot (12 s); the refusals below stay in the default run
def test_validate_json_and_plot(tmp_path, capsys):
    png = tmp_path / "validation.png"
    argv = ["validate", "--preset", "reference", "--realizations", "40", "--t1", "20", "--seed", "3", "--json", "--plot", str(png),
            "--amplitudes", "fixed"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scene"] == "reference" and out["realizations"] == 40 and out["t1"] == pytest.approx(20.0)
    assert out["amplitudes"] == "fixed"
    work = out["work"]["collision_work"]
    assert len(work["direct_mean"]) == 4 and len(work["model"]) == 4
    assert work["model_over_direct"][0] == pytest.approx(work["model"][0] / work["direct_mean"][0], rel=1e-12)
    assert out["direct_books_defect"] < 1e-12
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_validate_rejects_bad_realizations(capsys):
    assert main(["validate", "--realizations", "0", "--t1", "5"]) == 1
    assert "realizations" in capsys.readouterr().err
