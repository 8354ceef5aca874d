"""Running an ensemble: checks, batches of vmapped realisations, progress."""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
import warnings
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from .._limits import check_memory
from .._scene import Scene, anonymous
from ._constants import CONTACT_LAWS, DISPLACEMENTS, ContactLaw, Displacements, default_time_step, onset_cap, row_constants, time_grid
from .._excitation._envelopes import Stationary
from ._ground_motion import BaseMotion, record_coefficients, record_length, resolve_amplitudes
from ._degradation import kernel_laws
from ._model import DirectModel
from ._statistics import ContactStatistics
from ._result import DirectResult

def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_positive(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name}: must be > 0 and finite, got {value!r}")
    return x


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(f"{name}: expected one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def _check_state(name: str, value: Any, n: int) -> Array | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected {n} finite values (one per oscillator), got {np.asarray(value).tolist()!r}")
    return jnp.asarray(arr)


@eqx.filter_jit
def _run_newmark(model, base, offset, steps, save_every, iterations, u0, v0, history=False):
    """The JAX Newmark path (``integrator="newmark"``), vmapped over the realisations of ``base``
    (B, n, T) and, for absolute displacements, ``offset`` (B, 3, p, T)."""

    def one(acc, off):
        drive = {"acceleration": acc.T}
        if off is not None:
            drive["offset"] = jnp.moveaxis(off, -1, 0)
        sol, stats = model.solve(drive, steps, save_every, iterations, u0, v0, history)
        return sol.u, sol.v, sol.work["base"], -sol.work["damper"], stats, sol.residual, sol.force_scale, sol.history

    return jax.vmap(one)(base, offset)


def _split_constants(scene: Scene, dt: float, contact_law: str, constants: dict | None = None) -> tuple:
    """The scene's constants as the compiled loop takes them (NumPy, one value per oscillator or
    per contact, writable: Numba types a read-only array apart and would compile again);
    ``constants``: the scene's :func:`row_constants`, if known."""
    n = scene.n
    c = row_constants(scene) if constants is None else constants
    per = lambda x, size: np.array(np.broadcast_to(np.asarray(x, dtype=float), (size,)))
    return (
        per(scene.mass, n), per(scene.stiffness, n), per(c["damping"], n), per(scene.gap, n - 1),
        per(scene.contact_stiffness, n - 1), per(c["contact_damping"], n - 1), per(onset_cap(c["reduced_mass"], dt), n - 1),
        per(c["reduced_mass"], n - 1), contact_law == "no_tension", float(dt),
    )


def _split_batch(constants, base, offset, steps, save_every, late_after, u0, v0, history, laws):
    """The compiled split Newmark loop of :mod:`._kernel` over one batch: its output arrays (for
    :func:`_split_outputs`); ``laws``: the scene's :func:`~._degradation.kernel_laws`."""
    from ._kernel import STATS, integrate

    count, n = base.shape[0], base.shape[1]
    saves = steps // save_every + 1
    u = np.empty((count, saves, n))
    v = np.empty((count, saves, n))
    work = np.empty((count, 2, n))
    stats = np.empty((count, n - 1, len(STATS)))
    saved = np.empty((count, saves - 1, 3, n) if history else (1, 1, 3, n))
    scalars = np.empty((count, 2))
    degrading = laws[0]
    released = np.zeros((count, n) if degrading else (1, n))
    k_saved = np.empty((count, saves, n) if degrading else (1, 1, n))
    mass, stiffness, damping, gap, k_c, c_c, cap, m_i, cut, dt = constants
    integrate(
        base, offset if offset is not None else np.zeros((1, 3, n - 1, 1)), offset is not None,
        mass, stiffness, damping, gap, k_c, c_c, cap, m_i, cut, dt, int(steps), int(save_every), float(late_after),
        u0, v0, bool(history), u, v, work, stats, saved, scalars, *laws, released, k_saved,
    )
    return u, v, work, stats, saved, scalars, (released, k_saved) if degrading else None


def _split_outputs(u, v, work, stats, saved, scalars, history):
    """The outputs of :func:`_run_newmark` from the arrays of the compiled loop (all batches)
    (the damage's outputs apart)."""
    from ._kernel import STATS

    n = u.shape[-1]
    columns = {name: stats[..., k] for k, name in enumerate(STATS)}
    columns["closed"] = columns["closed"] > 0.5
    for name in ("onsets", "late_onsets", "completed"):
        columns[name] = columns[name].astype(np.int32)
    history_out = None
    if history:
        history_out = {"input": saved[:, :, 0], "internal": saved[:, :, 1], "collision": saved[:, :, 2, : n - 1]}
    return u, v, work[:, 0], work[:, 1], ContactStatistics(**columns), scalars[:, 1], scalars[:, 0], history_out


def _compile_split() -> float:
    """Compile (or load from Numba's cache) the split loop on a tiny problem; its time (s)."""
    from ._kernel import STATS, integrate

    tic = time.perf_counter()
    z = np.zeros
    integrate(z((1, 2, 3)), z((1, 3, 1, 1)), False, *(np.ones(2),) * 3, *(np.ones(1),) * 5, True, 0.1, 2, 1, 1.0,
              z(2), z(2), False, z((1, 3, 2)), z((1, 3, 2)), z((1, 2, 2)), z((1, 1, len(STATS))), z((1, 1, 3, 2)), z((1, 2)),
              False, z(4, np.int64), np.ones((4, 2, 2)), z((4, 2, 2)), np.ones((4, 2, 2)), z(2), z(1), z((1, 2)), z((1, 3, 2)))
    return time.perf_counter() - tic


def _progress(total: int, enabled: bool):
    if enabled:
        try:
            from tqdm.auto import tqdm

            return tqdm(total=total, desc="realisations", unit="real")
        except ImportError:
            pass
    return None


def _check_size(scene, t1, step, steps, length, realizations, batch, save_every, displacements, history=False) -> None:
    """Refuse an ensemble that cannot fit in memory, before anything is allocated: per batch in
    flight the complex coefficients and the base motions of each realisation (FFT length L), and
    in all the saved displacements, velocities and work of every realisation."""
    records = 1 + (3 if displacements == "absolute" else 0)
    in_flight = min(THREADS, math.ceil(realizations / batch))  # batches drawn side by side
    per_batch = in_flight * min(batch, realizations) * scene.n * length * (16.0 * records + 8.0 * records)
    saved = realizations * (steps // save_every + 1) * scene.n * 8.0 * (5 if history else 2)
    check_memory(
        per_batch + saved,
        f"a direct ensemble of {realizations} realisations of t1 = {t1:g} s at dt = {step:.3g} s ({steps} steps; "
        f"dt from band[1] = {float(scene.band[1]):g} Hz and the contact and oscillator periods)",
        "lower band[1], t1 or realizations, or give a larger dt",
    )


# threads that draw and integrate batches side by side (each batch: FFTs, then the compiled loop)
THREADS = max(1, min(4, os.cpu_count() or 1))


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    """The threads that run batches, kept for the process (new threads would each set up the
    FFT's plans again)."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=THREADS, thread_name_prefix="powerbalance-direct")
    return _POOL


def default_batch(scene: Scene, length: int, displacements: str, realizations: int) -> int:
    """Realisations per batch: at most 16 (on the 2-core machine 16 per batch measured 1.0 ms a
    realisation of the reference row against 1.3 ms at 64 and 2.6 ms at 1: large batches leave
    the caches, small ones pay Python's overhead), their coefficients and base motions in at most
    64 MB, and at least one batch per thread."""
    records = 1 + (3 if displacements == "absolute" else 0)
    per = scene.n * length * 24.0 * records
    return max(1, min(16, math.ceil(realizations / THREADS), int(2**26 // per)))


MOTIONS = ("auto", "record", "random")
INTEGRATORS = ("split", "newmark")


def simulate_direct(
    scene: Scene,
    t1: float,
    realizations: int | None = None,
    seed: int = 0,
    dt: float | None = None,
    contact_law: ContactLaw = "no_tension",
    displacements: Displacements = "relative",
    save_every: int | None = None,
    batch: int | None = None,
    progress: bool = True,
    iterations: int = 30,
    initial_displacement: ArrayLike | None = None,
    initial_velocity: ArrayLike | None = None,
    motion: str = "auto",
    history: bool = False,
    integrator: str = "split",
    amplitudes: str = "auto",
) -> DirectResult:
    """Integrate ``realizations`` independent realisations of the ground motion of ``scene``
    from rest over [0, t1] (s).

    ``integrator``: ``"split"`` (default) is Newmark's average acceleration with each
    oscillator's spring and damper implicit in closed form and the contact forces evaluated once
    per step at the predicted state, compiled with Numba and run in parallel over realisations
    (:mod:`powerbalance._direct._kernel`); ``"newmark"`` is the fully implicit average
    acceleration of :func:`solvers.newmark.solve_newmark` with ``iterations`` fixed-point
    iterations per step, in JAX (vmapped; the reference of the convergence table in
    ``docs/model.md`` § 9). Both book the work of every force so that the books close to
    round-off, and both see the same realisations.

    ``dt``: the largest step (default :func:`default_time_step`); the step used is t1/steps,
    with steps a multiple of ``save_every`` (default: about every 0.05 s). ``contact_law``:
    ``"no_tension"`` or ``"viscoelastic_gap"``; ``displacements``: ``"relative"`` or
    ``"absolute"``. Realisation i is drawn from ``realization_rng(seed, i)``, whatever the
    ``batch`` (default: as many as fit in about 256 MB) it runs in. ``initial_displacement``
    and ``initial_velocity`` (n,) replace the start at rest (e.g. a free impact with psd = 0).

    Accuracy at the default dt (reference, 200 realisations of 30 s): the ensemble-mean collision
    work per pair is within 0.21 % of its value at dt/8 with the split step, 0.80 % with the
    implicit one (``benchmarks/direct_speed.py``, convergence table in ``docs/model.md`` § 9);
    single contacts are less accurate (the onset's force jump gives a first-order error: a free
    impact's restitution is 1.1 % off at 1/50 of the contact period, 2·10⁻⁴ at 1/4000).
    ``progress`` shows a ``tqdm`` bar over realisations where tqdm is installed.

    ``motion``: ``"random"`` draws each realisation from the scene's spectrum and envelope
    (``amplitudes``, below); ``"record"`` drives every base with the scene's recorded motion itself, delayed by
    the wave (one realisation: the record is not random); ``"auto"`` (default) is ``"record"`` for
    a scene with a record, else ``"random"``. ``realizations`` defaults to 1000 (``"random"``) or
    1 (``"record"``). ``history``: also keep the input, internal and collision work at every
    saved time (``DirectResult.work_history``).

    ``amplitudes`` (random motion): ``"gaussian"`` (``"auto"``, the default, for random motion: a
    complex Gaussian coefficient per frequency bin, a Rayleigh amplitude and a random phase, so a
    Gaussian process of the scene's spectrum) or ``"fixed"`` (each bin at its spectral amplitude,
    the phase random: Shinozuka's form). Means are the same; under fixed amplitudes every
    realisation carries the same power over the FFT period, so the spread across realisations of
    the work and of failures is too small (reference without contacts: the variance of an
    oscillator's internal work at 120 s is 0.61–0.65 of the Gaussian one, whose growth the
    second-moment model's ``work_variance`` follows; ``docs/model.md`` § 14.3), and with it the
    number of realisations an accuracy needs. A record's own motion (``motion="record"``) has no
    draw: ``"auto"`` there, ``"fixed"`` in ``DirectResult.amplitudes``.
    """
    motion = _check_choice("motion", motion, MOTIONS)
    integrator = _check_choice("integrator", integrator, INTEGRATORS)
    if motion == "auto":
        motion = "record" if scene.record is not None else "random"
    if motion == "record" and scene.record is None:
        raise ValueError(f"motion: 'record' needs a scene with a record; {scene.name!r} has none")
    amplitudes = resolve_amplitudes(amplitudes, motion == "record")
    if realizations is None:
        realizations = 1 if motion == "record" else 1000
    realizations = _check_int("realizations", realizations, 1)
    if motion == "record" and realizations != 1:
        raise ValueError(f"realizations: the record is one realisation (motion='record'); got {realizations!r} (use motion='random' for an ensemble)")
    seed = _check_int("seed", seed, 0)
    t1 = _check_positive("t1", t1)
    constants = row_constants(scene)
    dt_max = default_time_step(scene, constants) if dt is None else _check_positive("dt", dt)
    contact_law = _check_choice("contact_law", contact_law, CONTACT_LAWS)
    displacements = _check_choice("displacements", displacements, DISPLACEMENTS)
    if save_every is None:
        save_every = max(1, round(0.05 / dt_max))
    save_every = _check_int("save_every", save_every, 1)
    if batch is not None:
        batch = _check_int("batch", batch, 1)
    iterations = _check_int("iterations", iterations, 1)
    u0 = _check_state("initial_displacement", initial_displacement, scene.n)
    v0 = _check_state("initial_velocity", initial_velocity, scene.n)
    if scene.damage is not None and integrator != "split":
        raise ValueError(f"integrator: a scene with damage runs on the split loop only (integrator='split'), got {integrator!r}")
    if displacements == "absolute" and (motion == "record" or not isinstance(scene.envelope, Stationary)):
        raise ValueError("displacements: 'absolute' takes stationary random motion only (a modulated or recorded "
                         "acceleration's base displacement is not drawn); use 'relative'")

    step, steps = time_grid(t1, dt_max, save_every)
    duration = scene.record.duration if motion == "record" else 0.0
    delays = constants["delay"]
    length = record_length(steps, step, float(np.max(delays)), duration)
    if batch is None:
        batch = default_batch(scene, length, displacements, realizations)
    _check_size(scene, t1, step, steps, length, realizations, batch, save_every, displacements, bool(history))
    record = None
    if motion == "record":
        record = record_coefficients(scene.record, np.asarray(scene.band), length, step)
    zero = np.zeros(scene.n)
    u0 = zero if u0 is None else np.array(u0, dtype=float)
    v0 = zero if v0 is None else np.array(v0, dtype=float)
    absolute = displacements == "absolute"
    compile_time = _compile_split() if integrator == "split" else float("nan")
    bar = _progress(realizations, progress)
    starts = list(range(0, realizations, batch))
    draw = BaseMotion(scene, step, steps, length, seed, record, absolute, delays, amplitudes).draw
    start, first_batch = time.perf_counter(), 0.0
    if integrator == "split":
        loop = _split_constants(scene, step, contact_law, constants)
        laws = kernel_laws(scene)

        def run(first: int):
            base, offset = draw(range(first, min(first + batch, realizations)))
            return _split_batch(loop, base, offset, steps, save_every, 0.5 * t1, u0, v0, bool(history), laws)

        parts = []
        if len(starts) == 1:
            parts.append(run(0))
            if bar is not None:
                bar.update(realizations)
        else:  # batches in threads: the FFTs and the compiled loop release the GIL
            for part, first in zip(_pool().map(run, starts), starts):
                parts.append(part)
                if bar is not None:
                    bar.update(min(batch, realizations - first))
    else:
        plain = anonymous(scene)
        if motion == "record":
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # said when the scene was built
                plain = plain.replace(record=None)  # its coefficients go in as an array: one compile per shape
        model = DirectModel(plain, jnp.asarray(step), contact_law, displacements, jnp.asarray(0.5 * t1))
        parts = []
        for first in starts:
            count = min(batch, realizations - first)
            tic = time.perf_counter()
            base, offset = draw(range(first, first + count))
            # padded to one batch shape: one compile whatever the number of realisations
            base = np.concatenate([base, np.zeros((batch - count,) + base.shape[1:])])[..., : steps + 1]
            if offset is not None:
                offset = np.concatenate([offset, np.zeros((batch - count,) + offset.shape[1:])])[..., : steps + 1]
            out = jax.block_until_ready(_run_newmark(model, jnp.asarray(base), None if offset is None else jnp.asarray(offset),
                                                     steps, save_every, iterations, jnp.asarray(u0), jnp.asarray(v0), bool(history)))
            parts.append(jax.tree.map(lambda x: np.asarray(x[:count]), out))
            if first == 0:
                first_batch = time.perf_counter() - tic
            if bar is not None:
                bar.update(count)
    if bar is not None:
        bar.close()
    elapsed = time.perf_counter() - start
    if integrator == "newmark":
        if len(parts) > 1:  # the first batch also compiled: estimate its run time by the others
            per_batch = (elapsed - first_batch) / (len(parts) - 1)
            compile_time = max(first_batch - per_batch, 0.0)
        else:
            compile_time = float("nan")  # one batch: compile and run are not told apart
    degraded = None
    if integrator == "split":
        if scene.damage is not None:
            degraded = {"released": np.concatenate([p[-1][0] for p in parts]),
                        "stiffness": np.concatenate([p[-1][1] for p in parts])}
        parts = [_split_outputs(*(np.concatenate(xs) for xs in zip(*(p[:-1] for p in parts))), bool(history))]
    u, v, w_in, w_int, stats, residual, scale, saved = jax.tree.map(lambda *xs: np.concatenate(xs), *parts)
    if saved is not None:  # (R, T, ·) from t₀ = 0 (all zero) on
        saved = {k: np.concatenate([np.zeros_like(x[:, :1]), x], axis=1) for k, x in saved.items()}
    return DirectResult(
        scene=scene,
        ts=np.arange(0, steps + 1, save_every) * step,
        displacement=u,
        velocity=v,
        input_work=w_in,
        internal_work=w_int,
        collision_work=stats.collision_work,
        contact_input_work=stats.contact_input_work,
        contacts=stats,
        residual=residual,
        force_scale=scale,
        dt=step,
        steps=steps,
        seed=seed,
        contact_law=contact_law,
        displacements=displacements,
        wall_time=elapsed - (0.0 if math.isnan(compile_time) or integrator == "split" else compile_time),
        compile_time=compile_time,
        work_history=saved,
        motion=motion,
        integrator=integrator,
        amplitudes=amplitudes,
        released_work=None if degraded is None else degraded["released"],
        stiffness_history=None if degraded is None else degraded["stiffness"],
    )
