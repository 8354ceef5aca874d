"""Running an ensemble: checks, batches of vmapped realisations, progress."""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from .._limits import check_memory
from .._scene import Scene, anonymous
from ._constants import CONTACT_LAWS, DISPLACEMENTS, ContactLaw, Displacements, default_time_step, time_grid
from .._excitation._envelopes import Stationary
from ._ground_motion import arrival_delays, realization_key, record_coefficients, record_length, sample_base_acceleration, sample_ground_motion
from ._model import DirectModel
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
def _run_batch(model, keys, steps, save_every, iterations, length, u0, v0, record=None, history=False):
    """Draw the ground motion of each key (or take the record's coefficients) and integrate it
    (vmapped over the keys)."""

    def one(key):
        if model.displacements == "absolute":
            g = sample_ground_motion(model.scene, model.dt, steps, key, length)
            drive = {"acceleration": g.acceleration, "velocity": g.velocity, "displacement": g.displacement}
        else:
            drive = {"acceleration": sample_base_acceleration(model.scene, model.dt, steps, key, length, record)}
        sol, stats = model.solve(drive, steps, save_every, iterations, u0, v0, history)
        work = sol.work
        return (
            sol.u,
            sol.v,
            work["base"],
            -work["damper"],
            stats,
            sol.residual,
            sol.force_scale,
            sol.history,
        )

    return jax.vmap(one)(keys)


def _progress(total: int, enabled: bool):
    if enabled:
        try:
            from tqdm.auto import tqdm

            return tqdm(total=total, desc="realisations", unit="real")
        except ImportError:
            pass
    return None


def _check_size(scene, t1, step, steps, length, realizations, batch, save_every, displacements, history=False) -> None:
    """Refuse an ensemble that cannot fit in memory, before anything is allocated: per batch the
    complex spectrum of each record (FFT length L) and the base motions at every step, and in all
    the saved displacements, velocities and work of every realisation."""
    records = 3 if displacements == "absolute" else 1
    per_batch = min(batch, realizations) * (3 * 16.0 * length + 3 * 8.0 * records * (steps + 1) * scene.n)
    saved = realizations * (steps // save_every + 1) * scene.n * 8.0 * (9 if history else 6)
    check_memory(
        per_batch + saved,
        f"a direct ensemble of {realizations} realisations of t1 = {t1:g} s at dt = {step:.3g} s ({steps} steps; "
        f"dt from band[1] = {float(scene.band[1]):g} Hz and the contact and oscillator periods)",
        "lower band[1], t1 or realizations, or give a larger dt",
    )


MOTIONS = ("auto", "record", "random")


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
) -> DirectResult:
    """Integrate ``realizations`` independent realisations of the ground motion of ``scene``
    from rest over [0, t1] (s), by Newmark average acceleration (module docstring).

    ``dt``: the largest step (default :func:`default_time_step`); the step used is t1/steps,
    with steps a multiple of ``save_every`` (default: about every 0.05 s). ``contact_law``:
    ``"no_tension"`` or ``"viscoelastic_gap"``; ``displacements``: ``"relative"`` or
    ``"absolute"``. Realisation i is drawn from ``realization_key(seed, i)``, whatever the
    ``batch`` (default min(realizations, 250)) it runs in; batches are vmapped and share one
    compiled program. ``iterations``: fixed-point iterations per step. ``initial_displacement``
    and ``initial_velocity`` (n,) replace the start at rest (e.g. a free impact with psd = 0).

    Accuracy at the default dt (reference, 30 s): the ensemble-mean collision work per pair is
    within 0.7 % of its value at dt/8; single contacts are less accurate (the restitution of a
    free impact is 5 % high without the cut, 0.7 % with it, from the first-order error of the
    force that jumps at the onset), and a quarter of the step brings both below 0.5 %.
    ``progress`` shows a ``tqdm`` bar over realisations where tqdm is installed.

    ``motion``: ``"random"`` draws each realisation from the scene's spectrum and envelope (random
    phases); ``"record"`` drives every base with the scene's recorded motion itself, delayed by
    the wave (one realisation: the record is not random); ``"auto"`` (default) is ``"record"`` for
    a scene with a record, else ``"random"``. ``realizations`` defaults to 1000 (``"random"``) or
    1 (``"record"``). ``history``: also keep the input, internal and collision work at every
    saved time (``DirectResult.work_history``).
    """
    motion = _check_choice("motion", motion, MOTIONS)
    if motion == "auto":
        motion = "record" if scene.record is not None else "random"
    if motion == "record" and scene.record is None:
        raise ValueError(f"motion: 'record' needs a scene with a record; {scene.name!r} has none")
    if realizations is None:
        realizations = 1 if motion == "record" else 1000
    realizations = _check_int("realizations", realizations, 1)
    if motion == "record" and realizations != 1:
        raise ValueError(f"realizations: the record is one realisation (motion='record'); got {realizations!r} (use motion='random' for an ensemble)")
    seed = _check_int("seed", seed, 0)
    t1 = _check_positive("t1", t1)
    dt_max = default_time_step(scene) if dt is None else _check_positive("dt", dt)
    contact_law = _check_choice("contact_law", contact_law, CONTACT_LAWS)
    displacements = _check_choice("displacements", displacements, DISPLACEMENTS)
    if save_every is None:
        save_every = max(1, round(0.05 / dt_max))
    save_every = _check_int("save_every", save_every, 1)
    batch = _check_int("batch", min(realizations, 250) if batch is None else batch, 1)
    iterations = _check_int("iterations", iterations, 1)
    u0 = _check_state("initial_displacement", initial_displacement, scene.n)
    v0 = _check_state("initial_velocity", initial_velocity, scene.n)
    if displacements == "absolute" and (motion == "record" or not isinstance(scene.envelope, Stationary)):
        raise ValueError("displacements: 'absolute' takes stationary random motion only (a modulated or recorded "
                         "acceleration's base displacement is not drawn); use 'relative'")

    step, steps = time_grid(t1, dt_max, save_every)
    duration = scene.record.duration if motion == "record" else 0.0
    length = record_length(steps, step, float(np.max(arrival_delays(scene))), duration)
    _check_size(scene, t1, step, steps, length, realizations, batch, save_every, displacements, bool(history))
    plain = anonymous(scene)
    if motion == "record":
        record = jnp.asarray(record_coefficients(scene.record, np.asarray(scene.band), length, step))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # said when the scene was built
            plain = plain.replace(record=None)  # its coefficients go in as an array: one compile per shape
    else:
        record = None
    model = DirectModel(plain, jnp.asarray(step), contact_law, displacements, jnp.asarray(0.5 * t1))
    bar = _progress(realizations, progress)
    parts, start = [], time.perf_counter()
    for first in range(0, realizations, batch):
        count = min(batch, realizations - first)
        indices = jnp.arange(first, first + batch)  # padded to one batch shape: one compile
        keys = jax.vmap(lambda i: realization_key(seed, i))(indices)
        tic = time.perf_counter()
        out = jax.block_until_ready(_run_batch(model, keys, steps, save_every, iterations, length, u0, v0, record, bool(history)))
        if first == 0:
            first_batch = time.perf_counter() - tic
        parts.append(jax.tree.map(lambda x: np.asarray(x[:count]), out))
        if bar is not None:
            bar.update(count)
    if bar is not None:
        bar.close()
    elapsed = time.perf_counter() - start
    if len(parts) > 1:  # the first batch also compiled: estimate its run time by the others
        per_batch = (elapsed - first_batch) / (len(parts) - 1)
        compile_time = max(first_batch - per_batch, 0.0)
    else:
        compile_time = float("nan")  # one batch: compile and run are not told apart
    u, v, w_in, w_int, stats, residual, scale, saved = jax.tree.map(lambda *xs: jnp.asarray(np.concatenate(xs)), *parts)
    if saved is not None:  # (R, T, ·) from t₀ = 0 (all zero) on
        saved = {k: jnp.concatenate([jnp.zeros_like(x[:, :1]), x], axis=1) for k, x in saved.items()}
    return DirectResult(
        scene=scene,
        ts=jnp.arange(0, steps + 1, save_every) * step,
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
        wall_time=elapsed - (0.0 if math.isnan(compile_time) else compile_time),
        compile_time=compile_time,
        work_history=saved,
        motion=motion,
    )
