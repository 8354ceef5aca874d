"""Command line: ``powerbalance run``, ``sweep``, ``sensitivity``, ``design``, ``validate``, ``separation`` and ``presets``."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings

import numpy as np

from ._paths import check_output_path

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="powerbalance", description="Power balance of a row of colliding oscillators.")
    sub = p.add_subparsers(dest="command")
    run = sub.add_parser("run", help="simulate a scene (default: the reference scene for 12 s)")
    run.add_argument("scene", nargs="?", help="scene TOML file")
    run.add_argument("--preset", help="a built-in scene (see `powerbalance presets`)")
    run.add_argument("--t1", type=float, default=12.0, help="final time in s (default 12)")
    run.add_argument("--model", default="paper", choices=["paper", "moments"],
                     help="paper (default: the paper's energies and phases) or moments (the second-moment model, docs/model.md § 11)")
    run.add_argument("--solver", default=None, help="auto (default: Tsit5, Rodas5P where stiff), tsit5, rodas5p, dopri5, dopri8, kvaerno5, ..., scipy-LSODA, ..., cvode-BDF, cvode-Adams, or paper")
    run.add_argument("--rtol", type=float, default=None, help="relative tolerance of an adaptive solver")
    run.add_argument("--atol", type=float, default=None, help="absolute tolerance of an adaptive solver")
    run.add_argument("--max-steps", type=int, default=None, help="step budget of an adaptive solver (default: auto and the implicit methods 4194304; explicit methods 1000 steps per cycle of the fastest oscillator, at least 8192)")
    run.add_argument("--refinement", type=int, default=None, help="paper scheme: K, steps of dt/K (default 1)")
    run.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    run.add_argument("--plot", metavar="FILE.png", help="write the paper's Figs. 7-9 as one PNG")
    run.add_argument("--plot-damage", metavar="FILE.png", help="a scene with damage: its damage indices and stiffness factors against time")
    sw = sub.add_parser("sweep", help="solve a grid of scenes (vmapped chunks), write a labelled Dataset")
    sw.add_argument("scene", nargs="?", help="scene TOML file (the base of the grid)")
    sw.add_argument("--preset", help="a built-in scene (default: reference)")
    sw.add_argument("--vary", action="append", default=[], metavar="FIELD=SPEC",
                    help="a swept field: FIELD=start:stop:count (linear), FIELD=start:stop:count:log, or FIELD=v1,v2,...; "
                         "repeat for a Cartesian grid (e.g. --vary gap=0.005:0.3:64 --vary contact_stiffness=10:1e4:32:log)")
    sw.add_argument("--t1", type=float, default=12.0, help="final time in s (default 12)")
    sw.add_argument("--model", default="paper", choices=["paper", "moments"], help="paper (default) or moments")
    sw.add_argument("--solver", default=None, help="an adaptive solver (default: the model's own)")
    sw.add_argument("--rtol", type=float, default=1e-8, help="relative tolerance (default 1e-8)")
    sw.add_argument("--atol", type=float, default=1e-12, help="absolute tolerance (default 1e-12)")
    sw.add_argument("--chunk-size", type=int, default=64, help="scenes per vmapped solve (default 64)")
    sw.add_argument("--order", default="auto", help="auto (default: the grid's order), pilot (ranked by a coarse solve's steps), given, or a scene field")
    sw.add_argument("--output", metavar="FILE", help="write the Dataset: FILE.nc (netCDF), FILE.zarr (streamed) or FILE.csv")
    sw.add_argument("--plot", metavar="FILE.png", help="collision work per pair: a heatmap (two axes) or lines (one axis)")
    sw.add_argument("--pounding", type=float, default=None, metavar="P",
                    help="also each scene's pounding probability by t1 and the gap at which it is P (e.g. 0.1)")
    sw.add_argument("--json", action="store_true", help="print one JSON object")
    sens = sub.add_parser("sensitivity", help="Jacobian of the work at t1 with respect to scene fields")
    sens.add_argument("scene", nargs="?", help="scene TOML file")
    sens.add_argument("--preset", help="a built-in scene (default: reference)")
    sens.add_argument("--t1", type=float, default=12.0, help="final time in s (default 12)")
    sens.add_argument("--of", default="collision_work", help="output: collision_work (default), total_collision_work, internal_work, energy, ...")
    sens.add_argument("--wrt", default="gap,contact_stiffness", help="comma-separated scene fields (default gap,contact_stiffness)")
    sens.add_argument("--mode", default="auto", choices=["auto", "forward", "reverse"])
    sens.add_argument("--model", default="paper", choices=["paper", "moments"], help="paper (default) or moments")
    sens.add_argument("--solver", default="tsit5", help="adaptive diffrax solver, or paper (forward mode)")
    sens.add_argument("--json", action="store_true", help="print one JSON object")
    des = sub.add_parser("design", help="choose the infill of each gap by gradient (contact stiffness and loss factor)")
    des.add_argument("scene", nargs="?", help="scene TOML file")
    des.add_argument("--preset", help="a built-in scene (default: reference)")
    des.add_argument("--t1", type=float, default=12.0, help="final time in s (default 12)")
    des.add_argument("--objective", default="max_collision_work",
                     choices=["max_collision_work", "max_internal_work", "total_collision_work"])
    des.add_argument("--stiffness-bounds", default="1,1000", help="contact stiffness bounds lo,hi in N/m (default 1,1000)")
    des.add_argument("--loss-bounds", default="0.1,2", help="contact loss factor bounds lo,hi (default 0.1,2)")
    des.add_argument("--steps", type=int, default=40, help="optimiser steps (default 40)")
    des.add_argument("--json", action="store_true", help="print one JSON object")
    val = sub.add_parser("validate", help="the power balance against an ensemble of direct time histories")
    val.add_argument("scene", nargs="?", help="scene TOML file")
    val.add_argument("--preset", help="a built-in scene (default: reference)")
    val.add_argument("--realizations", type=int, default=1000, help="direct simulations (default 1000)")
    val.add_argument("--t1", type=float, default=60.0, help="final time in s (default 60; the second half is the steady state)")
    val.add_argument("--seed", type=int, default=0, help="seed of the ground motions (default 0)")
    val.add_argument("--model", default="paper", choices=["paper", "moments"], help="paper (default) or moments")
    val.add_argument("--contact-law", default="no_tension", choices=["no_tension", "viscoelastic_gap"])
    val.add_argument("--displacements", default="relative", choices=["relative", "absolute"])
    val.add_argument("--amplitudes", default="auto", choices=["auto", "gaussian", "fixed"],  # _ground_motion.AMPLITUDES
                     help="the ground motion's draw: gaussian (auto, default: a Gaussian process) or fixed (spectral amplitudes, random phases)")
    val.add_argument("--json", action="store_true", help="print one JSON object")
    val.add_argument("--plot", metavar="FILE.png", help="collision work per pair, direct against the model")
    val.add_argument("--plot-history", metavar="FILE.png",
                     help="energies and work against time, the model against the ensemble's mean and band (modulated or recorded motion)")
    sep = sub.add_parser("separation", help="the probability of pounding, and the gap that keeps it below a target")
    sep.add_argument("scene", nargs="?", help="scene TOML file")
    sep.add_argument("--preset", help="a built-in scene (default: reference)")
    sep.add_argument("--t1", type=float, default=60.0, help="duration in s (default 60)")
    sep.add_argument("--probability", type=float, default=0.1, help="target probability of at least one contact by t1 (default 0.1)")
    sep.add_argument("--rule", default="integral", choices=["integral", "madsen_krenk", "vanmarcke", "poisson"],  # pb.FIRST_PASSAGE_RULES, without importing JAX
                     help="first-passage rule (default integral: the integral equation of the first-passage density, its kernel "
                          "qualified by the motion a mean period before; madsen_krenk: the same with Rice's joint rate alone, "
                          "about half the cost; vanmarcke, poisson: hazard rules)")
    sep.add_argument("--wrt", nargs="+", metavar="FIELD",
                     choices=["mass", "stiffness", "loss_factor", "gap", "wave_speed", "psd"],  # pb SEPARATION_PARAMETERS, without importing JAX
                     help="also print d(required gap)/d(FIELD) of every pair (implicit function theorem; "
                          "mass, stiffness, loss_factor, gap, wave_speed, psd; one-sided where two buildings are the same)")
    sep.add_argument("--json", action="store_true", help="print one JSON object")
    sep.add_argument("--plot", metavar="FILE.png", help="pounding probability of each pair against its gap, the required gap and the rules marked")
    st = sub.add_parser("steady", help="the stationary powers of a stationary scene (second-moment model), solved for directly")
    st.add_argument("scene", nargs="?", help="scene TOML file")
    st.add_argument("--preset", help="a built-in scene (default: reference)")
    st.add_argument("--t1", type=float, default=None, help="also the works at t1 s by the linearised lag (docs/model.md § 11.8)")
    st.add_argument("--bandwidth", type=int, default=None, help="neighbour blocks kept (default: all)")
    st.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    sub.add_parser("presets", help="list the built-in scenes")
    for command in sub.choices.values():
        command.add_argument("--no-cache", action="store_true",
                             help="do not use the persistent compilation cache (see POWERBALANCE_CACHE)")
    return p


# The persistent compilation cache of the command line: a second `powerbalance run` in a new
# process loads its compiled solve from disk instead of compiling it again. Location:
# $POWERBALANCE_CACHE, else $XDG_CACHE_HOME/powerbalance/jax, else ~/.cache/powerbalance/jax;
# POWERBALANCE_CACHE=off (or --no-cache) turns it off.
CACHE_OFF = ("off", "0", "no", "none", "false")


def cache_dir() -> str | None:
    """Where the command line keeps compiled solves (None: off)."""
    value = os.environ.get("POWERBALANCE_CACHE")
    if value is not None:
        return None if value.strip().lower() in CACHE_OFF or not value.strip() else os.path.expanduser(value)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "powerbalance", "jax")


def _use_cache(off: bool) -> None:
    path = None if off else cache_dir()
    if path is None:
        return
    import jax

    try:  # a cache that cannot be written is no reason to fail: one warning, then on without it
        os.makedirs(path, exist_ok=True)
        import tempfile

        with tempfile.NamedTemporaryFile(dir=path, prefix=".probe-"):
            pass
    except OSError as error:
        print(f"powerbalance: warning: the compilation cache {path!r} cannot be used ({error.strerror or error}); "
              f"running without it (set POWERBALANCE_CACHE to another folder, or to off)", file=sys.stderr)
        return
    jax.config.update("jax_compilation_cache_dir", path)
    # and the traced solves themselves, so that a warm run skips tracing (powerbalance._analysis._exported)
    from ._analysis._exported import use_store

    try:
        use_store(os.path.join(path, "programs"))
    except OSError as error:  # e.g. a file where the folder should be: on without the store
        print(f"powerbalance: warning: the program store {os.path.join(path, 'programs')!r} cannot be used "
              f"({error.strerror or error}); tracing every solve", file=sys.stderr)
    # JAX keeps no program with a host callback in the cache, and equinox's runtime checks are
    # host callbacks unless EQX_ON_ERROR says otherwise. The only ones traced into a solve are
    # diffrax's checks of the saved times, which the command line's inputs pass by construction
    # (simulate and sweep check them before anything is traced); under "nan" a failed check would
    # give NaN, which the device-side finiteness check of every solve turns into a SolveError.
    # An EQX_ON_ERROR set by the user is left as it is.
    if "EQX_ON_ERROR" not in os.environ:
        import equinox._errors as errors

        if getattr(errors, "EQX_ON_ERROR", None) == "raise":
            errors.EQX_ON_ERROR = "nan"
    # every compile is worth keeping: the solves compile in seconds, each cached entry loads in milliseconds
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _table(summary: dict) -> str:
    n = summary["n"]
    damaged = "damage_index" in summary
    fail = lambda t: "-" if t is None else f"{t:.4g} s"  # noqa: E731
    chance = summary.get("failure_probability")  # the second-moment model's
    head_p = f" {'P(failed)':>10}" if chance else ""
    p_of = lambda kind, r: f" {chance[kind][r]:>10.3g}" if chance else ""  # noqa: E731
    lines = [
        f"scene {summary['scene']}  n = {n}  t1 = {summary['t1']:g} s  "
        + ("" if summary.get("model", "paper") == "paper" else f"model {summary['model']}  ")
        + f"solver {summary['solver']}",
        "",
        f"{'oscillator':>10} {'final energy (J)':>17} {'internal work (J)':>18}"
        + (f" {'released (J)':>13} {'damage index':>13} {'failed at':>10}{head_p}" if damaged else ""),
    ]
    for r in range(n):
        lines.append(f"{r + 1:>10} {summary['final_energy'][r]:>17.6g} {summary['internal_work'][r]:>18.6g}"
                     + (f" {summary['released_work'][r]:>13.6g} {summary['damage_index'][r]:>13.4g}"
                        f" {fail(summary['failure_time']['oscillator'][r]):>10}{p_of('oscillator', r)}" if damaged else ""))
    if n > 1:
        lines += ["", f"{'pair':>10} {'collision work (J)':>19}" + (f" {'damage index':>13} {'failed at':>10}{head_p}" if damaged else "")]
        for r in range(n - 1):
            lines.append(f"{f'{r + 1}-{r + 2}':>10} {summary['collision_work'][r]:>19.6g}"
                         + (f" {summary['contact_damage_index'][r]:>13.4g} {fail(summary['failure_time']['contact'][r]):>10}"
                            f"{p_of('contact', r)}" if damaged else ""))
    lines += [
        "",
        f"input work          {summary['input_work']:.6g} J",
        f"internal work       {sum(summary['internal_work']):.6g} J",
        f"collision work      {sum(summary['collision_work']):.6g} J",
    ]
    if damaged:
        lines.append(f"released work       {sum(summary['released_work']):.6g} J (stored energy released by softening)")
    lines += [
        f"books closing error {summary['balance_error']:.3g} J (input - stored - dissipated"
        + (" - released" if damaged else "") + ")",
        f"steps               {summary['steps']} ({summary['rejected_steps']} rejected)",
        f"wall time           {summary['wall_time_s']:.3g} s (including compilation)",
    ]
    return "\n".join(lines)


def _scene(args):
    """The scene a subcommand names: a TOML file, or a preset (default: reference)."""
    from ._io import load_scene, preset

    if args.scene and args.preset:
        raise ValueError("give a scene file or --preset, not both")
    return load_scene(args.scene) if args.scene else preset(args.preset or "reference")


def _run(args) -> int:
    from ._models import MODELS
    from ._analysis._simulate import simulate

    scene = _scene(args)
    options = {}
    if args.rtol is not None:
        options["rtol"] = args.rtol
    if args.atol is not None:
        options["atol"] = args.atol
    if args.max_steps is not None:
        options["max_steps"] = args.max_steps
    solver = args.solver or MODELS[args.model].default_solver
    if solver == "paper" and ("rtol" in options or "atol" in options):
        raise ValueError("--rtol/--atol apply to adaptive solvers, not to the paper scheme")
    if args.refinement is not None and solver != "paper":
        raise ValueError(f"--refinement: an option of the paper scheme (--solver paper), not of {solver}")
    if solver.startswith("scipy-") and "max_steps" in options:
        raise ValueError(f"--max-steps: scipy.integrate.solve_ivp has no step budget; not an option of {solver}")
    if args.refinement is not None:
        from solvers import PaperScheme

        solver = PaperScheme(refinement=args.refinement)
    if args.plot:
        check_output_path(args.plot, "--plot")
    if args.plot_damage:
        check_output_path(args.plot_damage, "--plot-damage")
        if scene.damage is None:
            raise ValueError(f"--plot-damage: the scene {scene.name!r} has no [damage] table")
    result = simulate(scene, args.t1, model=args.model, solver=solver, **options)
    summary = result.summary()
    print(json.dumps(summary) if args.json else _table(summary))
    if args.plot:
        from ._plot import plot_result

        plot_result(result, args.plot)
        if not args.json:
            print(f"plot written to {args.plot}")
    if args.plot_damage:
        from ._plot import plot_damage

        plot_damage(result, args.plot_damage)
        if not args.json:
            print(f"damage plot written to {args.plot_damage}")
    return 0


def _spec(text: str):
    """The values of one ``--vary FIELD=SPEC``, refused by name where a count is not a positive
    integer or a value is not a finite number."""
    import numpy as np

    field, sep, spec = text.partition("=")
    field = field.strip().replace("-", "_")
    if not sep or not field or not spec:
        raise ValueError(f"--vary: expected FIELD=start:stop:count[:log] or FIELD=v1,v2,..., got {text!r}")
    syntax = f"--vary {field}: expected start:stop:count[:log] or v1,v2,..., got {spec!r}"

    def number(word: str, what: str) -> float:
        try:
            value = float(word)
        except ValueError:
            raise ValueError(f"{syntax} ({what} {word!r} is not a number)") from None
        if not math.isfinite(value):
            raise ValueError(f"--vary {field}: {what} must be a finite number, got {word.strip()!r}")
        return value

    if ":" in spec:
        parts = spec.split(":")
        if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] not in ("log", "lin")):
            raise ValueError(syntax)
        start, stop = number(parts[0], "start"), number(parts[1], "stop")
        try:
            count = int(parts[2])
        except ValueError:
            raise ValueError(f"--vary {field}: the count must be a positive integer, got {parts[2]!r}") from None
        if count < 1:
            raise ValueError(f"--vary {field}: the count must be a positive integer, got {count}")
        if len(parts) == 4 and parts[3] == "log":
            if start <= 0 or stop <= 0:
                raise ValueError(f"--vary {field}: a log axis needs start and stop > 0, got {spec!r}")
            return field, np.geomspace(start, stop, count)
        return field, np.linspace(start, stop, count)
    return field, np.array([number(v, "value") for v in spec.split(",")])


def _sweep(args) -> int:
    import numpy as np

    from ._analysis._chunk import STATUS
    from ._analysis._sweep import sweep

    scene = _scene(args)
    if not args.vary:
        raise ValueError("--vary: give at least one swept field, e.g. --vary gap=0.005:0.3:64")
    axes = dict(_spec(v) for v in args.vary)
    if len(axes) != len(args.vary):
        raise ValueError("--vary: each field once")
    if args.output:
        from ._analysis._sweep import OUTPUTS

        check_output_path(args.output, "--output", OUTPUTS)
    if args.plot:
        check_output_path(args.plot, "--plot")
        if len(axes) > 2:
            raise ValueError(f"--plot: draws a sweep over one or two axes, got {len(axes)} ({', '.join(axes)})")
    ds = sweep(scene, args.t1, model=args.model, solver=args.solver, rtol=args.rtol, atol=args.atol,
               chunk_size=args.chunk_size, order=args.order, output=args.output,
               progress=not args.json and sys.stderr.isatty(), pounding=args.pounding, **axes)
    status = np.asarray(ds["status"].values).ravel()
    total = np.asarray(ds["total_collision_work"].values).ravel()
    attrs = ds.attrs
    summary = {
        "scene": scene.name, "model": attrs["model"], "solver": attrs["solver"], "t1": args.t1,
        "axes": {k: [float(np.min(v)), float(np.max(v)), int(len(v))] for k, v in axes.items()},
        "scenes": int(status.size), "failed": int(np.sum(status != 0)), "status_meanings": {str(k): v for k, v in STATUS.items()},
        "status_counts": {str(k): int(np.sum(status == k)) for k in np.unique(status)},
        "total_collision_work_range": [float(np.nanmin(total)), float(np.nanmax(total))] if np.any(np.isfinite(total)) else None,
        "wall_time_s": float(attrs["wall_time_s"]), "scenes_per_s": float(attrs["scenes_per_s"]),
        "imbalance": float(attrs["imbalance"]), "chunks": int(attrs["chunks"]), "output": args.output,
    }
    if args.pounding is not None:
        p = ds["pounding_probability"].values.reshape(-1, ds.sizes["pair"])
        g = ds["required_gap"].values.reshape(-1, ds.sizes["pair"])
        summary["pounding"] = {
            "level": args.pounding,
            "probability_range": [[float(np.nanmin(p[:, r])), float(np.nanmax(p[:, r]))] for r in range(p.shape[1])],
            "required_gap_range": [[float(np.nanmin(g[:, r])), float(np.nanmax(g[:, r]))] for r in range(g.shape[1])],
        }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"scene {scene.name}  t1 = {args.t1:g} s  model {attrs['model']}  solver {attrs['solver']}")
        for k, (lo, hi, count) in summary["axes"].items():
            print(f"  {k:<20} {count} values, {lo:g} ... {hi:g}")
        print(f"\nscenes              {summary['scenes']} ({summary['failed']} failed)")
        if summary["total_collision_work_range"]:
            lo, hi = summary["total_collision_work_range"]
            print(f"total collision work {lo:.6g} ... {hi:.6g} J")
        print(f"wall time           {summary['wall_time_s']:.3g} s ({summary['scenes_per_s']:.4g} scenes/s, including compilation)")
        print(f"chunks              {summary['chunks']} (imbalance {summary['imbalance']:.3g})")
        if args.pounding is not None:
            print(f"\n{'pair':>6} {'P(contact by t1)':>22} {f'gap for P = {args.pounding:g} (m)':>26}")
            for r, ((plo, phi), (glo, ghi)) in enumerate(zip(summary["pounding"]["probability_range"],
                                                             summary["pounding"]["required_gap_range"])):
                print(f"{f'{r + 1}-{r + 2}':>6} {f'{plo:.3g} ... {phi:.3g}':>22} {f'{glo:.4g} ... {ghi:.4g}':>26}")
        if summary["failed"]:
            print("status              " + ", ".join(f"{c} x {STATUS[int(k)]} ({k})" for k, c in summary["status_counts"].items()))
        if args.output:
            print(f"Dataset written to {args.output}")
    if args.plot:
        from ._plot import plot_sweep

        plot_sweep(ds, args.plot)
        if not args.json:
            print(f"plot written to {args.plot}")
    if summary["failed"] == summary["scenes"]:
        first = next(iter(summary["status_counts"]))
        print(f"powerbalance: solve failed: every scene of the sweep failed ({STATUS[int(first)]}); "
              f"simulate one of them (powerbalance run) to see why", file=sys.stderr)
        return 1
    return 0


def _sensitivity(args) -> int:
    import numpy as np

    from ._analysis._sensitivity import sensitivity

    scene = _scene(args)
    sens = sensitivity(scene, args.t1, of=args.of, wrt=args.wrt, mode=args.mode, solver=args.solver,
                       model=args.model)
    if args.json:
        out = sens.to_dict()
        out["scene"], out["t1"] = scene.name, args.t1
        print(json.dumps(out))
        return 0
    print(f"scene {scene.name}  t1 = {args.t1:g} s  d {sens.of} / d ({', '.join(sens.wrt)})  mode {sens.mode}")
    for f in sens.wrt:
        jac = np.atleast_2d(sens.jacobian[f]) if np.ndim(sens.jacobian[f]) < 2 else sens.jacobian[f]
        if np.ndim(sens.jacobian[f]) == 1 and len(sens.output_labels) > 1:
            jac = np.asarray(sens.jacobian[f])[:, None]
        cols = sens.input_labels[f]
        print()
        w = max(max(len(c) for c in cols), 12) + 2
        print(f"{'':>30}" + "".join(f"{c:>{w}}" for c in cols))
        if len(sens.output_labels) == 1:
            jac = np.atleast_2d(np.asarray(sens.jacobian[f]).reshape(-1))
        for label, row in zip(sens.output_labels, jac):
            print(f"{label:>30}" + "".join(f"{v:>{w}.6g}" for v in np.atleast_1d(row)))
    print(f"\nwall time {sens.wall_time:.3g} s (including compilation)")
    return 0


def _bounds(text: str, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{name}: expected lo,hi, got {text!r}") from None
    return lo, hi


def _design(args) -> int:
    from ._analysis._design import design

    scene = _scene(args)
    bounds = {
        "contact_stiffness": _bounds(args.stiffness_bounds, "--stiffness-bounds"),
        "contact_loss_factor": _bounds(args.loss_bounds, "--loss-bounds"),
    }
    d = design(scene, args.t1, bounds=bounds, objective=args.objective, max_steps=args.steps)
    if args.json:
        print(json.dumps({
            "scene": scene.name, "t1": args.t1, "objective": args.objective,
            "fields": {k: v.tolist() for k, v in d.fields.items()}, "collision_work": d.collision_work.tolist(),
            "objective_start": d.objective_start, "objective_reached": d.objective, "solves": d.solves,
            "grid_objective": d.grid_objective, "grid_fields": d.grid_fields, "grid_solves": d.grid_solves,
        }))
        return 0
    print(f"scene {scene.name}  t1 = {args.t1:g} s  minimise {args.objective}\n")
    print(d.table())
    return 0


def _separation(args) -> int:
    from ._analysis._pounding import pounding_probability, separation

    scene = _scene(args)
    if args.plot:
        check_output_path(args.plot, "--plot")
    sep = separation(scene, args.t1, args.probability, rule=args.rule, wrt=args.wrt)
    now = pounding_probability(scene, args.t1, rule=args.rule)
    if args.json:
        out = sep.to_dict()
        out["gap"] = [float(g) for g in scene.gap]
        out["probability_at_gap"] = now.final.tolist()
        out["mean_contacts_at_gap"] = now.mean_contacts[-1].tolist()
        print(json.dumps(out))
    else:
        print(f"scene {scene.name}  t1 = {args.t1:g} s  target probability {args.probability:g}  rule {args.rule}\n")
        print(f"{'pair':>6} {'gap (m)':>9} {'P(contact)':>11} {'mean contacts':>14}")
        for r in range(scene.n - 1):
            print(f"{f'{r + 1}-{r + 2}':>6} {float(scene.gap[r]):>9.4g} {now.final[r]:>11.3f} {now.mean_contacts[-1, r]:>14.3g}")
        print()
        print(sep.table())
        print("\nrequired gap: P(at least one contact by t1) = the target, from the contact-free relative motion; "
              "ABS, SRSS, double difference: from each building's peak at the same probability")
        if sep.derivatives:
            print()
            print(sep.derivative_table())
    if args.plot:
        from ._plot import plot_separation

        plot_separation(scene, args.t1, sep, args.plot)
        if not args.json:
            print(f"plot written to {args.plot}")
    return 0


def _steady(args) -> int:
    from ._analysis._steady import steady_state
    from ._models import MomentModel

    scene = _scene(args)
    if args.t1 is not None and not (math.isfinite(args.t1) and args.t1 > 0):
        raise ValueError(f"--t1: expected a positive number of seconds, got {args.t1!r}")
    state = steady_state(scene, model=MomentModel(bandwidth=args.bandwidth))
    summary = state.summary(args.t1)
    if args.json:
        print(json.dumps(summary))
        return 0
    n = scene.n
    lines = [f"scene {scene.name}  n = {n}  model moments  stationary state ({summary['iterations']} iterations)", ""]
    lines.append(f"{'oscillator':>10} {'energy (J)':>12} {'internal power (W)':>19}" + (f" {'internal work at t1 (J)':>24}" if args.t1 else ""))
    for r in range(n):
        extra = f" {summary['internal_work'][r]:>24.6g}" if args.t1 else ""
        lines.append(f"{r + 1:>10} {summary['energy'][r]:>12.6g} {summary['internal_power'][r]:>19.6g}" + extra)
    if n > 1:
        lines += ["", f"{'pair':>10} {'collision power (W)':>20} {'lag (s)':>8}" + (f" {'collision work at t1 (J)':>25}" if args.t1 else "")]
        lag = np.asarray(state.collision_lag)
        for r in range(n - 1):
            extra = f" {summary['collision_work'][r]:>25.6g}" if args.t1 else ""
            lines.append(f"{f'{r + 1}-{r + 2}':>10} {summary['collision_power'][r]:>20.6g} {lag[r]:>8.3g}" + extra)
    lines += [
        "",
        f"input power         {summary['input_power']:.6g} W",
        f"internal power      {sum(summary['internal_power']):.6g} W",
        f"collision power     {sum(summary['collision_power']):.6g} W",
        f"books closing error {summary['balance_error']:.3g} W (input - internal - collision)",
        f"wall time           {summary['wall_time_s']:.3g} s (including compilation)",
    ]
    if args.t1:
        lines.insert(-1, f"works at t1 = {args.t1:g} s: power x t1 + the linearised transient's offset (docs/model.md § 11.8)")
    print("\n".join(lines))
    return 0


def _validate(args) -> int:
    from ._analysis._validate import validate

    scene = _scene(args)
    for option, path in (("--plot", args.plot), ("--plot-history", args.plot_history)):
        if path:
            check_output_path(path, option)
    v = validate(scene, args.t1, args.realizations, args.seed, model=args.model, contact_law=args.contact_law,
                 displacements=args.displacements, amplitudes=args.amplitudes, progress=not args.json and sys.stderr.isatty())
    if args.json:
        print(json.dumps(v.summary()))
    else:
        print(f"scene {scene.name}  t1 = {v.t1:g} s  {v.realizations} direct realisations (seed {v.seed}, "
              f"dt = {v.direct.dt:.4g} s, {v.contact_law}, {v.displacements} displacements, {v.direct.amplitudes} amplitudes)\n")
        print(v.table())
        compiled = "including compile" if math.isnan(v.direct_compile_s) else "compile apart"
        print(f"\ndirect ensemble {v.direct_wall_s:.3g} s ({compiled}); power balance {v.model_wall_s * 1e3:.3g} ms; "
              f"direct books close to {v.books_defect:.1e} of the input")
    if args.plot:
        from ._plot import plot_validation

        plot_validation(v, args.plot)
        if not args.json:
            print(f"plot written to {args.plot}")
    if args.plot_history:  # plot_history refuses, by name, an ensemble without work histories
        from ._plot import plot_history

        plot_history(v, args.plot_history)
        if not args.json:
            print(f"plot written to {args.plot_history}")
    return 0


def _joined(argv: list[str]) -> list[str]:
    """``--option -1e-6`` as ``--option=-1e-6``: argparse reads a word that starts with a dash and
    is not a plain negative number (``-1e-6``, ``-inf``) as an option, and exits with its own
    "expected one argument"; joined, the value reaches the check that names it."""
    out, i = [], 0
    while i < len(argv):
        word = argv[i]
        if word.startswith("--") and "=" not in word and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            try:
                float(argv[i + 1])
            except ValueError:
                pass
            else:
                out.append(f"{word}={argv[i + 1]}")
                i += 2
                continue
        out.append(word)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    argv = _joined(list(sys.argv[1:] if argv is None else argv))
    args = _parser().parse_args(argv)
    command = args.command or "run"
    if command == "run" and args.command is None:
        args = _parser().parse_args(["run"])
    try:
        _use_cache(getattr(args, "no_cache", False))
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            if command == "sweep":
                return _sweep(args)
            if command == "presets":
                from ._io import preset, preset_names

                for name in preset_names():
                    s = preset(name)
                    motion = f"record {s.record.name}" if s.record is not None else s.spectrum.name
                    print(
                        f"{name:<22} n = {s.n}  gap = {float(s.gap[0]):g} m  "
                        f"k_c = {float(s.contact_stiffness[0]):g} N/m  eta_c = {float(s.contact_loss_factor[0]):g}  {motion}"
                        + ("  degrading" if s.damage is not None else "")
                    )
                return 0
            if command == "sensitivity":
                return _sensitivity(args)
            if command == "design":
                return _design(args)
            if command == "validate":
                return _validate(args)
            if command == "separation":
                return _separation(args)
            if command == "steady":
                return _steady(args)
            return _run(args)
    except Exception as e:  # one clear line, non-zero exit
        from solvers import SolveError

        kind = "solve failed" if isinstance(e, SolveError) else "error"
        print(f"powerbalance: {kind}: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
