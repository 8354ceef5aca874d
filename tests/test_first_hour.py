"""What a new user hit in a first hour (the command line, records, the Python API): each bad
input gets a one-line refusal naming the parameter, the value and the cause, before any work
(the sweep is replaced by a trap where the refusal must come first), or it works."""

import os
import sys
import warnings

import numpy as np
import pytest
import xarray as xr

import powerbalance as pb
from powerbalance._analysis import _sweep
from powerbalance._analysis._chunk import STATUS
from powerbalance._analysis._simulate import IMPLICIT_STEPS, MIN_STEPS, STEPS_PER_CYCLE
from powerbalance._cli import _parser, main


def refused(argv, capsys, *fragments, code=1):
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert err.startswith("powerbalance:") and err.count("\n") == 0, err
    for f in fragments:
        assert f in err, (f, err)
    return err


@pytest.fixture
def no_sweep(monkeypatch):
    """A sweep that must never start: the refusal comes before any work."""

    def trap(*args, **kwargs):
        raise AssertionError("the sweep ran before the refusal")

    monkeypatch.setattr(_sweep, "sweep", trap)


# --- the command line ---------------------------------------------------------------------------


def test_an_infinite_stop_is_named_without_a_numpy_warning(capsys, no_sweep):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        refused(["sweep", "--vary", "gap=0.1:inf:3"], capsys, "--vary gap", "stop", "'inf'")


@pytest.mark.parametrize("count", ["0", "-3", "2.5"])
def test_a_count_that_is_not_a_positive_integer_is_named(count, capsys, no_sweep):
    refused(["sweep", "--vary", f"gap=0.1:0.2:{count}"], capsys, "--vary gap", "count must be a positive integer", count)


def test_a_negative_tolerance_reaches_its_check(capsys):
    """argparse would read -1e-6 as an option (exit 2, "expected one argument")."""
    refused(["run", "--rtol", "-1e-6"], capsys, "rtol", "-1e-06")
    refused(["sweep", "--atol", "-1e-12", "--vary", "gap=0.1,0.2", "--t1", "1"], capsys, "atol", "-1e-12")


@pytest.mark.parametrize(
    "argv, fragments",
    [
        (["--output", "/nonexistent/dir/grid.nc"], ["output", "/nonexistent/dir", "does not exist"]),
        (["--output", "__DIR__/folder.nc"], ["output", "is a folder"]),
        (["--output", "grid.txt"], ["output", ".nc, .zarr, .csv", "grid.txt"]),
        (["--plot", "/nonexistent/dir/grid.png"], ["--plot", "/nonexistent/dir", "does not exist"]),
        (["--vary", "contact_stiffness=10,20", "--vary", "loss_factor=0.1,0.2", "--plot", "__DIR__/grid.png"],
         ["--plot", "one or two axes", "got 3"]),
    ],
)
def test_outputs_are_refused_before_the_sweep(argv, fragments, tmp_path, capsys, no_sweep):
    (tmp_path / "folder.nc").mkdir()
    argv = [a.replace("__DIR__", str(tmp_path)) for a in argv]
    refused(["sweep", "--vary", "gap=0.05,0.1", *argv], capsys, *fragments)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc is Linux's")
def test_an_output_in_a_pseudo_filesystem_is_refused(capsys, no_sweep):
    refused(["sweep", "--vary", "gap=0.05,0.1", "--output", "/proc/grid.nc"], capsys, "output", "cannot write in '/proc'")


def test_run_and_validate_plots_are_checked_before_the_solve(capsys, monkeypatch):
    from powerbalance._analysis import _simulate, _validate

    def trap(*args, **kwargs):
        raise AssertionError("solved before the refusal")

    monkeypatch.setattr(_simulate, "simulate", trap)
    monkeypatch.setattr(_validate, "validate", trap)
    refused(["run", "--plot", "/nonexistent/dir/run.png"], capsys, "--plot", "does not exist")
    refused(["validate", "--plot-history", "/nonexistent/dir/h.png"], capsys, "--plot-history", "does not exist")


def _failed_dataset(status):
    status = np.asarray(status)
    return xr.Dataset(
        {"status": ("gap", status), "total_collision_work": ("gap", np.full(status.shape, np.nan))},
        attrs={"model": "moments", "solver": "tsit5", "wall_time_s": 1.0, "scenes_per_s": 2.0, "imbalance": 1.0, "chunks": 1},
    )


def test_a_sweep_whose_scenes_all_failed_exits_non_zero_and_says_why(capsys, monkeypatch):
    monkeypatch.setattr(_sweep, "sweep", lambda *a, **k: _failed_dataset([4, 4]))
    assert main(["sweep", "--model", "moments", "--vary", "gap=0.05,0.1"]) == 1
    out, err = capsys.readouterr()
    assert "2 x left_domain (4)" in out
    assert err.startswith("powerbalance: solve failed: every scene of the sweep failed (left_domain)") and err.count("\n") == 1


def test_a_sweep_with_some_failures_exits_zero_and_names_the_statuses(capsys, monkeypatch):
    monkeypatch.setattr(_sweep, "sweep", lambda *a, **k: _failed_dataset([0, 1]))
    assert main(["sweep", "--vary", "gap=0.05,0.1", "--json"]) == 0
    import json

    summary = json.loads(capsys.readouterr().out)
    assert summary["failed"] == 1 and summary["status_meanings"] == {str(k): v for k, v in STATUS.items()}


def test_the_max_steps_help_states_the_defaults():
    helps = {a.dest: a.help for a in _parser()._subparsers._group_actions[0].choices["run"]._actions}
    text = helps["max_steps"]
    assert str(IMPLICIT_STEPS) in text and str(MIN_STEPS) in text and f"{STEPS_PER_CYCLE} steps per cycle" in text


# --- sweeps that cannot fit, long axes -----------------------------------------------------------


def test_a_grid_that_cannot_fit_is_refused_before_its_axes_are_solved(monkeypatch):
    monkeypatch.setenv("POWERBALANCE_MEMORY", str(8e9))
    ref = pb.preset("reference")
    with pytest.raises(ValueError, match=r"a sweep of 100000000 scenes held in memory .* Zarr store"):
        pb.sweep(ref, gap=np.linspace(0.01, 0.2, 10_000), contact_stiffness=np.geomspace(1, 100, 10_000))


def test_a_long_axis_is_checked_as_an_array_and_names_the_bad_value():
    from powerbalance._analysis._lanes import Grid

    ref = pb.preset("reference")
    gaps = np.linspace(0.01, 0.2, 1_000_000)
    assert Grid(ref, {"gap": gaps}).size == 1_000_000
    gaps[765_432] = np.nan
    with pytest.raises(ValueError, match=r"gap\[765432\] of the sweep: gap: must be finite"):
        Grid(ref, {"gap": gaps})
    gaps[765_432] = -0.5  # the smallest value stands for the axis: refused by the scene's own check
    with pytest.raises(ValueError, match=r"gap\[765432\] of the sweep: gap"):
        Grid(ref, {"gap": gaps})


def test_a_zarr_output_without_zarr_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "zarr", None)  # import zarr -> ImportError
    with pytest.raises(ValueError, match=r"output: writing .* needs the zarr package: pip install 'powerbalance\[scale\]'"):
        pb.sweep(pb.preset("reference"), gap=[0.1], output=str(tmp_path / "grid.zarr"))


# --- records and scene files ---------------------------------------------------------------------


def _write(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return str(path)


def test_an_all_zero_record_is_refused_by_name(tmp_path):
    path = _write(tmp_path, "quiet.txt", "".join(f"{0.02 * i:g} 0\n" for i in range(50)))
    with pytest.raises(ValueError, match=r"record 'quiet': every sample is zero"):
        pb.record_excitation(pb.read_record(path, units="g"), (0.1, 10.0))


def test_a_record_too_short_for_the_fit_is_refused_by_name(tmp_path):
    path = _write(tmp_path, "short.txt", "0 0.1\n0.02 0.2\n0.04 -0.1\n")
    with pytest.raises(ValueError, match=r"record 'short': 3 samples are too few to fit its envelope"):
        pb.record_excitation(pb.read_record(path, units="g"), (0.1, 10.0))


def test_a_binary_record_or_scene_file_is_named(tmp_path):
    blob = bytes(range(256)) * 4
    with pytest.raises(ValueError, match=r"record file '.*blob.txt': not a text file"):
        pb.read_record(_write(tmp_path, "blob.txt", blob), units="g")
    with pytest.raises(ValueError, match=r"scene file '.*blob.toml': not a text file"):
        pb.load_scene(_write(tmp_path, "blob.toml", b"name = '\xff\xfe'\n"))


def test_uneven_times_blame_the_uneven_step(tmp_path):
    path = _write(tmp_path, "uneven.txt", "0 0.1\n0.02 0.2\n0.04 0.1\n0.07 0.3\n0.09 0.1\n")
    with pytest.raises(ValueError) as caught:
        pb.read_record(path, units="g")
    message = str(caught.value)
    assert "step 3 (from 0.04 s to 0.07 s) is 0.03 s where most steps are 0.02 s" in message
    assert "np.float64" not in message


# --- the Python API ------------------------------------------------------------------------------


@pytest.mark.parametrize("t1", ["12", None, [12.0]])
def test_simulate_names_a_t1_that_is_not_a_number(t1):
    with pytest.raises(TypeError, match=r"t1: expected a number of seconds"):
        pb.simulate(pb.preset("reference"), t1)


@pytest.mark.parametrize("name, value, what", [("energy0", [1.0, 2.0], "5 \\(one per oscillator"),
                                               ("phase0", [0.1] * 5, "4 \\(one per pair")])
def test_initial_states_of_the_wrong_length_are_named(name, value, what):
    with pytest.raises(ValueError, match=rf"{name}: expected one number or {what} of the scene\), got shape"):
        pb.simulate(pb.preset("reference"), 1.0, **{name: value})


def test_sweep_of_a_preset_name_says_how_to_load_it():
    with pytest.raises(TypeError, match=r"got the string 'reference' \(a preset by name: pb.sweep\(pb.preset\('reference'\)"):
        pb.sweep("reference", gap=[0.1])


@pytest.mark.slow  # 5-11 s on 2 cores: the default suite stays within 5 minutes
def test_plot_history_of_a_result_draws_its_histories(tmp_path):
    result = pb.simulate(pb.preset("reference"), 1.0, solver="paper")
    path = tmp_path / "history.png"
    pb.plot_history(result, path)
    assert path.stat().st_size > 10_000
    with pytest.raises(TypeError, match=r"validations\[0\]: expected a powerbalance.Validation"):
        pb.plot_history([object()], tmp_path / "x.png")


def test_plot_paths_are_checked_before_drawing(tmp_path):
    with pytest.raises(ValueError, match=r"path: the folder .* does not exist"):
        pb.plot_sweep(None, "/nonexistent/dir/sweep.png")


# --- the second-moment model ---------------------------------------------------------------------


def test_moments_with_an_undamped_oscillator_is_refused_by_name():
    scene = pb.preset("reference").replace(loss_factor=[0.1, 0.0, 0.1, 0.1, 0.0])
    with pytest.raises(ValueError, match=r"loss_factor: the second-moment model needs every oscillator damped.*oscillator\(s\) 2, 5"):
        pb.simulate(scene, 1.0, model="moments")


@pytest.mark.slow  # 5-11 s on 2 cores: the default suite stays within 5 minutes
def test_moments_of_the_reference_over_half_a_second():
    """With the equivalent input the reference over 0.5 s is refused ('pair 1-2's relative
    displacement variance is negative (-1 of the largest)': the Lyapunov transient from rest dips
    below zero, docs/model.md § 11.7); the default input="auto" answers with the spectral input,
    positive by construction."""
    result = pb.simulate(pb.preset("reference"), 0.5, model="moments")
    assert result.model.input == "spectral"
    assert np.all(np.isfinite(np.asarray(result.collision_work[-1])))
    assert result.model.negative_variance(result.state)[0] >= -1e-12


def test_import_is_lazy():
    """``import powerbalance`` imports neither diffrax, SciPy's integrators, the direct simulator
    nor matplotlib (a new process: this one has them all)."""
    import subprocess

    code = ("import sys, powerbalance as pb; heavy = [m for m in ('diffrax', 'scipy.integrate', 'numba', 'matplotlib', "
            "'xarray', 'powerbalance._direct', 'openseespy') if m in sys.modules]; print(heavy); "
            "assert pb.Scene is pb.__getattr__('Scene') and 'simulate' in dir(pb)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={**os.environ}, check=True)
    assert out.stdout.strip() == "[]", out.stdout


# --- the compilation cache -----------------------------------------------------------------------


def test_an_unusable_cache_gives_one_warning_and_the_command_goes_on(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("POWERBALANCE_CACHE", str(blocker / "jax"))  # under a file: cannot be made
    assert main(["presets"]) == 0
    out, err = capsys.readouterr()
    assert "reference" in out
    assert err.startswith("powerbalance: warning: the compilation cache") and "running without it" in err and err.count("\n") == 1


@pytest.mark.slow  # a new process (3-4 s); its sibling for the compilation cache runs by default
def test_an_unusable_program_store_gives_one_warning_and_the_command_goes_on(tmp_path):
    """A file where the store's folder should be (`programs/` of the cache): one warning, and
    the command goes on tracing its solves (a new process: the cache is set process-wide)."""
    import subprocess

    (tmp_path / "jax").mkdir()
    (tmp_path / "jax" / "programs").write_text("")
    env = {**os.environ, "POWERBALANCE_CACHE": str(tmp_path / "jax")}
    out = subprocess.run([sys.executable, "-m", "powerbalance", "presets"], capture_output=True, text=True, env=env)
    assert out.returncode == 0 and "reference" in out.stdout
    assert out.stderr.startswith("powerbalance: warning: the program store") and "tracing every solve" in out.stderr
    assert out.stderr.count("\n") == 1


@pytest.mark.slow
def test_a_corrupt_cache_entry_is_compiled_again(tmp_path):
    """Every entry of a warm cache overwritten with garbage: the next run compiles again and
    prints the same table."""
    import subprocess

    env = {**os.environ, "POWERBALANCE_CACHE": str(tmp_path / "jax")}
    argv = [sys.executable, "-m", "powerbalance", "run", "--t1", "1", "--json"]
    first = subprocess.run(argv, capture_output=True, text=True, env=env, check=True)
    entries = [p for p in (tmp_path / "jax").rglob("*") if p.is_file()]
    assert entries
    for p in entries:
        p.write_bytes(b"not a compiled program")
    again = subprocess.run(argv, capture_output=True, text=True, env=env)
    assert again.returncode == 0, again.stderr
    import json

    a, b = json.loads(first.stdout), json.loads(again.stdout)
    assert a["collision_work"] == b["collision_work"]


@pytest.mark.slow  # 5-11 s on 2 cores: the default suite stays within 5 minutes
def test_moments_early_saved_states_outside_the_domain_warn():
    """The reference over 12 s: the final state is in the domain, but the transient from rest
    dips below zero early (measured: 19 of the 241 saved states, to -1 of the largest, up to
    t ~ 1 s); the result comes with a warning naming when to read it from."""
    with pytest.warns(pb.ValidityWarning, match=r"saved states up to t = [0-9.]+ s hold a negative variance"):
        pb.simulate(pb.preset("reference"), 12.0, model="moments")


def test_a_long_full_band_moments_solve_warns_first(monkeypatch):
    """n = 80 with bandwidth=None (4n(2n − 1) + 5n − 1 = 51 279 values): the warning comes before anything is traced (the solve itself
    is stopped here by a trap)."""
    from powerbalance._analysis import _simulate

    def trap(*args, **kwargs):
        raise RuntimeError("solve reached")

    monkeypatch.setattr(_simulate, "_solve_compiled", trap)
    row = pb.Scene(mass=1.0, stiffness=12.0, loss_factor=0.1, gap=0.1, contact_stiffness=100.0, contact_loss_factor=1.0,
                   psd=0.1, band=[0, 5], wave_speed=1.0, n=80)
    with pytest.warns(pb.ValidityWarning, match=r"full band \(bandwidth=None\) on n = 80 carries 5.13e\+04 values"):
        with pytest.raises(RuntimeError, match="solve reached"):
            pb.simulate(row, 1.0, model="moments")


@pytest.mark.slow  # two new processes, one of them compiling (8-12 s on 2 cores)
def test_a_warm_run_is_served_from_disk_without_diffrax(tmp_path):
    """The second `powerbalance run` with the same cache loads the exported solve
    (powerbalance._analysis._exported): it neither traces the integrator nor imports diffrax,
    SciPy's integrators or the sparsity patterns, and prints the same numbers."""
    import json
    import subprocess

    env = {**os.environ, "POWERBALANCE_CACHE": str(tmp_path / "jax")}
    code = ("import sys, powerbalance._cli as c; rc = c.main(['run', '--t1', '2', '--json']); "
            "print([m for m in ('diffrax', 'scipy.integrate', 'scipy.sparse', 'solvers.adaptive') if m in sys.modules], file=sys.stderr); "
            "sys.exit(rc)")
    cold = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert "diffrax" in cold.stderr  # the first run traces
    assert len(list((tmp_path / "jax" / "programs").glob("*.jaxexport"))) == 1
    warm = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert warm.stderr.strip().splitlines()[-1] == "[]", warm.stderr
    assert json.loads(warm.stdout)["collision_work"] == json.loads(cold.stdout)["collision_work"]
