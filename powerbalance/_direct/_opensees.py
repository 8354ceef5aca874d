"""One realisation of a scene in OpenSees (``openseespy``, the ``validation`` extra), to check
the direct simulator of :mod:`powerbalance._direct` against an independent code.

The model, in one dimension (one degree of freedom per node):

- a base node and a mass node per oscillator; between them a ``zeroLength`` element with an
  ``Elastic`` material (kᵣ) and one with a ``Viscous`` material (cᵣ = ηᵣkᵣ/ωᵣ, exponent 1);
- between mass nodes r and r+1 a ``zeroLength`` element with a ``ViscoelasticGap`` material
  (k_c, c_c = η_ck_c/ω̂_i, gap −Δᵣ). Its deformation is ε = Uᵣ₊₁ − Uᵣ; it closes when ε < −Δᵣ,
  i.e. δᵣ = Uᵣ − Uᵣ₊₁ − Δᵣ > 0, and then carries the stress K(ε + Δ) + Cε̇ = −(k_cδ + c_cδ̇) (< 0
  in compression), with no cut at zero: it pulls while δ̇ < 0 near the end of a contact. Match it
  with ``simulate_direct(..., contact_law="viscoelastic_gap")``;
- ``displacements="absolute"`` (default): a ``MultipleSupport`` pattern, each base carrying its
  own delayed ``groundMotion`` (displacement, velocity and acceleration ``Path`` series of the
  same realisation as :func:`powerbalance._direct._ground_motion.sample_ground_motion`, on the same
  grid) through ``imposedMotion``; the nodes hold absolute displacements, so the contact acts on
  them (the direct simulator's ``displacements="absolute"``). The nodes start at the base's
  position and velocity at t = 0, at rest relative to it;
- ``displacements="relative"``: fixed bases and a load −mᵣaᵣ(t) on each mass (a ``Plain``
  pattern per mass), the direct simulator's default equations exactly.

Newmark average acceleration at the same dt, Newton iterations to a displacement-increment norm
of ``tolerance``. Newton has no solution to find when a contact closes in the last fraction
≈ c_c dt/(4m_i) of a step (the dashpot force jumps there; the direct simulator caps it instead,
see :mod:`powerbalance._direct`): such a step is retried as two half steps, recursively.

Contact work is not an OpenSees output: it is summed from each gap element's stress σ and
deformation ε, W_c = Σ ½(σₙ + σₙ₊₁)(εₙ₊₁ − εₙ) (= ∫F dδ, F = −σ, δ = −ε − Δ), over every
(sub)step.
"""

from __future__ import annotations

import os
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._relations._contact import contact_damping
from ._constants import DISPLACEMENTS, damping_coefficient, default_time_step, time_grid
from ._ground_motion import arrival_delays, record_length, resolve_amplitudes, sample_ground_motion
from .._excitation._envelopes import Stationary
from .._scene import Scene, anonymous
from ._simulate import _check_choice, _check_int, _check_positive

__all__ = ["OpenSeesResult", "simulate_opensees"]


class OpenSeesResult(eqx.Module):
    """``ts`` (T,) every step (s); ``displacement`` and ``velocity`` (T, n), relative to the base;
    ``collision_work`` (n−1,) W_c at t1 (J); ``halved_steps``: how many steps needed half steps;
    ``dt``, ``steps``."""

    ts: Float[Array, " T"]
    displacement: Float[Array, "T n"]
    velocity: Float[Array, "T n"]
    collision_work: Float[Array, " n-1"]
    halved_steps: int = eqx.field(static=True)
    dt: float = eqx.field(static=True)
    steps: int = eqx.field(static=True)


def _opensees() -> Any:
    try:
        import openseespy.opensees as ops
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "simulate_opensees needs openseespy: install the 'validation' extra "
            "(pip install 'powerbalance[validation]')"
        ) from e
    except RuntimeError as e:  # pragma: no cover - openseespy's own error where BLAS/LAPACK is missing
        raise ImportError(
            f"openseespy is installed but does not load ({e}); on Debian it needs libblas3 and liblapack3"
        ) from e
    return ops


def _path(ops, tag: int, dt: float, values: np.ndarray) -> None:
    ops.timeSeries("Path", tag, "-dt", dt, "-values", *map(float, values))


def _build(ops, scene: Scene, dt: float, motion, displacements: str) -> None:
    """Nodes, elements and the excitation of the module docstring."""
    n = scene.n
    mass = np.asarray(scene.mass)
    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    for r in range(n):
        ops.node(1 + r, 0.0)
        ops.node(1 + n + r, 0.0, "-mass", float(mass[r]))
    stiffness, damping = np.asarray(scene.stiffness), np.asarray(damping_coefficient(scene))
    k_c, c_c, gap = np.asarray(scene.contact_stiffness), np.asarray(contact_damping(scene)), np.asarray(scene.gap)
    for r in range(n):
        ops.uniaxialMaterial("Elastic", 1 + r, float(stiffness[r]))
        ops.uniaxialMaterial("Viscous", 1 + n + r, float(damping[r]), 1.0)
        ops.element("zeroLength", 1 + r, 1 + r, 1 + n + r, "-mat", 1 + r, "-dir", 1)
        ops.element("zeroLength", 1 + n + r, 1 + r, 1 + n + r, "-mat", 1 + n + r, "-dir", 1)
    for r in range(n - 1):
        tag = 1 + 2 * n + r
        ops.uniaxialMaterial("ViscoelasticGap", tag, float(k_c[r]), float(c_c[r]), -float(gap[r]))
        ops.element("zeroLength", tag, 1 + n + r, 2 + n + r, "-mat", tag, "-dir", 1)
    acceleration = np.asarray(motion.acceleration)
    if displacements == "relative":
        for r in range(n):
            ops.fix(1 + r, 1)
            _path(ops, 1 + r, dt, -mass[r] * acceleration[:, r])
            ops.pattern("Plain", 1 + r, 1 + r)
            ops.load(1 + n + r, 1.0)
            # Newmark starts from the committed acceleration: the one of the load at t = 0
            ops.setNodeAccel(1 + n + r, 1, -float(acceleration[0, r]), "-commit")
        ops.constraints("Plain")
    else:
        disp, vel = np.asarray(motion.displacement), np.asarray(motion.velocity)
        ops.pattern("MultipleSupport", 1)
        for r in range(n):
            _path(ops, 3 * r + 1, dt, disp[:, r])
            _path(ops, 3 * r + 2, dt, vel[:, r])
            _path(ops, 3 * r + 3, dt, acceleration[:, r])
            ops.groundMotion(1 + r, "Plain", "-disp", 3 * r + 1, "-vel", 3 * r + 2, "-accel", 3 * r + 3)
            ops.imposedMotion(1 + r, 1, 1 + r)
        for r in range(n):
            for node in (1 + r, 1 + n + r):
                ops.setNodeDisp(node, 1, float(disp[0, r]), "-commit")
                ops.setNodeVel(node, 1, float(vel[0, r]), "-commit")
            ops.setNodeAccel(1 + r, 1, float(acceleration[0, r]), "-commit")
        ops.constraints("Transformation")


def _analysis(ops, tolerance: float, max_iterations: int) -> None:
    ops.numberer("Plain")
    ops.system("FullGeneral")
    ops.test("NormDispIncr", tolerance, max_iterations)
    ops.algorithm("Newton")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")


class _Gaps:
    """Stress and deformation of the gap elements, and the trapezoidal contact work."""

    def __init__(self, ops, n: int):
        self.ops, self.n = ops, n
        self.work = np.zeros(n - 1)
        self.stress, self.strain = self.read()

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        ops, n = self.ops, self.n
        u = np.array([ops.nodeDisp(1 + n + r, 1) for r in range(n)])
        stress = np.array([ops.eleResponse(1 + 2 * n + r, "material", 1, "stress")[0] for r in range(n - 1)])
        return stress, u[1:] - u[:-1]

    def book(self) -> None:
        stress, strain = self.read()
        self.work += 0.5 * (self.stress + stress) * (strain - self.strain)
        self.stress, self.strain = stress, strain


def _advance(ops, gaps: _Gaps, dt: float, halvings: int) -> int:
    """One step of length dt, as two half steps (recursively) where Newton fails; returns how
    many halvings it took (0: none)."""
    if ops.analyze(1, dt) == 0:
        gaps.book()
        return 0
    if halvings == 0:
        raise RuntimeError(f"OpenSees: no convergence at t = {ops.getTime():.6g} s even with the step halved")
    deepest = 0
    for _ in range(2):
        deepest = max(deepest, 1 + _advance(ops, gaps, dt / 2, halvings - 1))
    return deepest


def simulate_opensees(
    scene: Scene,
    t1: float,
    seed: int = 0,
    realization: int = 0,
    dt: float | None = None,
    displacements: str = "absolute",
    tolerance: float = 1e-12,
    max_iterations: int = 100,
    max_halvings: int = 10,
    amplitudes: str = "auto",
) -> OpenSeesResult:
    """Realisation ``realization`` of ensemble ``seed`` (the one ``simulate_direct(scene, t1,
    seed=seed)`` draws as that index), integrated by OpenSees on the grid
    ``time_grid(t1, dt, 1)`` (dt default :func:`powerbalance._direct.default_time_step`). Pass
    the same ``dt``, ``save_every=1`` and ``contact_law="viscoelastic_gap"`` to the direct
    simulator to compare step by step; ``amplitudes``: its draw (``"auto"``: ``"gaussian"``, or ``"fixed"``,
    as ``simulate_direct``'s)."""
    if scene.record is not None or not isinstance(scene.envelope, Stationary):
        raise ValueError(f"scene: the OpenSees cross-check takes stationary random motion; {scene.name!r} has a "
                         f"{'record' if scene.record is not None else scene.envelope.name + ' envelope'}")
    from .._damage._damage import refuse_damage

    refuse_damage(scene, "the OpenSees cross-check")
    t1 = _check_positive("t1", t1)
    seed = _check_int("seed", seed, 0)
    realization = _check_int("realization", realization, 0)
    dt_max = default_time_step(scene) if dt is None else _check_positive("dt", dt)
    displacements = _check_choice("displacements", displacements, DISPLACEMENTS)
    amplitudes = resolve_amplitudes(amplitudes)
    ops = _opensees()  # after the checks: a bad argument is named whether or not OpenSees imports
    step, steps = time_grid(t1, dt_max, 1)
    plain = anonymous(scene)
    length = record_length(steps, step, float(np.max(arrival_delays(plain))))
    # one sample past t1: OpenSees' accumulated time may step just beyond the last one, where a
    # Path series returns 0
    motion = sample_ground_motion(plain, step, steps + 1, seed, realization, length, amplitudes)
    n = scene.n
    ops.logFile(os.devnull, "-noEcho")  # ViscoelasticGap reports every impact (silenced for the session)
    try:
        _build(ops, plain, step, motion, displacements)
        _analysis(ops, tolerance, max_iterations)
        gaps = _Gaps(ops, n)
        u = np.empty((steps + 1, n))
        v = np.empty((steps + 1, n))
        halved = 0

        def record(i: int) -> None:
            u[i] = [ops.nodeDisp(1 + n + r, 1) for r in range(n)]
            v[i] = [ops.nodeVel(1 + n + r, 1) for r in range(n)]

        record(0)
        for i in range(1, steps + 1):
            halved += _advance(ops, gaps, step, max_halvings) > 0
            record(i)
    finally:
        ops.wipe()
    if displacements == "absolute":
        u -= np.asarray(motion.displacement)[:-1]
        v -= np.asarray(motion.velocity)[:-1]
    return OpenSeesResult(
        ts=jnp.arange(steps + 1) * step,
        displacement=jnp.asarray(u),
        velocity=jnp.asarray(v),
        collision_work=jnp.asarray(gaps.work),
        halved_steps=int(halved),
        dt=step,
        steps=steps,
    )
