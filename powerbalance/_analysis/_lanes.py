"""The scenes of a sweep as lanes: a Cartesian grid of scene-field values over a base scene, or a
list of scenes, each lane's values made on demand (a grid of 10⁶ scenes is never built whole).

A lane carries the scene's excitation too (its spectrum and envelope modules, their parameters
stacked over the lanes): a grid may vary a parameter of the base scene's spectrum
(``ground_frequency``, ``ground_damping``, ``high_pass_frequency``, ``high_pass_damping``) or
envelope (``rise``, ``hold``, ``decay``, ``decay_rate``, ``rise_rate``) like a scene field; a list
of scenes is solved in groups of one row length and one kind of excitation. A scene's damage
(``docs/model.md`` § 14) is carried the same way, and a grid may vary its laws' parameters
(``damage.<property>.loss``, ``damage.<property>.reference_work``) and capacities
(``damage.capacity``, ``damage.contact_capacity``), one value for every element or one vector
per lane.

Each swept value is checked once, by building the base scene with it (the checks of
:class:`~powerbalance.Scene`, with their messages); every field is checked element by element,
so a grid of checked values holds only valid scenes. A long axis (more than ``CHECK_EACH``
values) is checked as an array: 10⁶ values in milliseconds, not an hour.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, Sequence

import equinox as eqx
import jax
import numpy as np

from .._damage._damage import element_of, parameter_names, parameter_path, with_parameter as with_damage_parameter
from .._scene import Scene, ValidityWarning, caller_stacklevel
from ._program import DAMAGE_FIELDS, EXCITATION_FIELDS, SCENE_FIELDS

# the modules a lane carries beside the scene's arrays (stacked over the lanes): the excitation's
# and the damage's (None: constant properties)
MODULE_FIELDS = EXCITATION_FIELDS + DAMAGE_FIELDS

__all__ = ["Axis", "Grid", "SceneList", "lanes_of", "EXCITATION_AXES"]

# scene field -> the dimension its per-element values run over (None: a scalar field)
FIELD_DIMS = {
    "mass": "oscillator", "stiffness": "oscillator", "loss_factor": "oscillator",
    "gap": "pair", "contact_stiffness": "pair", "contact_loss_factor": "pair",
    "psd": None, "wave_speed": None, "band": "band_edge",
}

# a parameter of the excitation a grid may vary -> the scene's module that holds it (each one
# scalar; the spectra's and envelopes' parameter names do not overlap, nor with the fields above)
EXCITATION_AXES = {
    "ground_frequency": "spectrum", "ground_damping": "spectrum",
    "high_pass_frequency": "spectrum", "high_pass_damping": "spectrum",
    "rise": "envelope", "hold": "envelope", "decay": "envelope", "decay_rate": "envelope", "rise_rate": "envelope",
}


def _parameters(module: eqx.Module) -> dict[str, Any]:
    """The constructor's arguments of a spectrum or envelope (its array fields, by name)."""
    return {f.name: getattr(module, f.name) for f in dataclasses.fields(module)}


def with_parameter(module: eqx.Module, name: str, value: float) -> eqx.Module:
    """``module`` built anew with ``name`` set to ``value`` (its constructor's checks and messages)."""
    return type(module)(**{**_parameters(module), name: value})


def _stacked(module: eqx.Module, b: int) -> eqx.Module:
    """``module`` with every parameter broadcast to (b,): one per lane, as vmap takes them."""
    return jax.tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (b,) + np.shape(x)).copy(), module)


def excitation_key(scene: Scene) -> tuple:
    """What a compiled solve is specialised on in a scene's excitation and damage: the kinds of its
    spectrum, envelope and laws and the shapes of their parameters (a table's length)."""
    parts = []
    for f in MODULE_FIELDS:
        leaves, tree = jax.tree_util.tree_flatten(getattr(scene, f))
        parts.append((tree, tuple(np.shape(x) for x in leaves)))
    return tuple(parts)


@dataclasses.dataclass(frozen=True)
class Axis:
    """One swept field: its values (k,) for one value per lane broadcast over the field, or
    (k, size) for a whole per-oscillator or per-pair (or band) vector per lane."""

    field: str
    values: np.ndarray

    @property
    def per_element(self) -> bool:
        return self.values.ndim == 2


def _excitation_names(base: Scene) -> list[str]:
    return [name for name, owner in EXCITATION_AXES.items() if base.record is None and hasattr(getattr(base, owner), name)]


def _axis(field: str, values: Any, base: Scene) -> Axis:
    if field in EXCITATION_AXES:
        owner = EXCITATION_AXES[field]
        module = getattr(base, owner)
        if base.record is not None:
            raise ValueError(f"{field}: the base scene {base.name!r} takes a record, whose spectrum and envelope are fitted "
                             "to it; sweep a scene with a given spectrum and envelope instead")
        if not hasattr(module, field):
            raise ValueError(f"{field}: the base scene's {owner} ({module.name}) has no such parameter; "
                             f"its excitation's parameters: {', '.join(_excitation_names(base)) or 'none'}")
        arr = _as_values(field, values)
        if arr.ndim != 1 or arr.shape[0] == 0:
            raise ValueError(f"{field}: expected a non-empty flat list of values, got shape {arr.shape}")
        return Axis(field, arr)
    if field.startswith("damage."):
        return _damage_axis(field, values, base)
    if field not in FIELD_DIMS:
        extra, damage = _excitation_names(base), parameter_names(base.damage, tables=False)
        raise ValueError(f"{field}: not a scene field to sweep; choose among {', '.join(FIELD_DIMS)}"
                         + (f" or the excitation's {', '.join(extra)}" if extra else "")
                         + (f" or the damage's {', '.join(damage)}" if damage else ""))
    arr = _as_values(field, values)
    size = {"oscillator": base.n, "pair": base.n - 1, "band_edge": 2, None: 1}[FIELD_DIMS[field]]
    if field == "band" and arr.ndim == 1 and arr.shape[0] != 0:
        raise ValueError(f"band: sweep a list of [f_lo, f_hi] pairs, got {arr.tolist()!r}")
    _check_shape(field, arr, size)
    if arr.ndim == 2 and FIELD_DIMS[field] is None:
        raise ValueError(f"{field}: a scalar field; sweep a flat list of values, got shape {arr.shape}")
    return Axis(field, arr)


def _damage_axis(field: str, values: Any, base: Scene) -> Axis:
    """An axis over a parameter of the base scene's damage laws or capacities: a flat list (one
    value for every element) or a list of vectors of one value per oscillator or pair."""
    if base.damage is None:
        raise ValueError(f"{field}: the base scene {base.name!r} has no damage to sweep; give it a Damage "
                         "(a [damage] table in its file) first")
    if field.endswith(".factor") and parameter_path(base.damage, field) is not None:
        raise ValueError(f"{field}: a table is not swept value by value; sweep a list of scenes with their own tables")
    if parameter_path(base.damage, field) is None:
        raise ValueError(f"{field}: not a parameter of the base scene's damage; its parameters: "
                         f"{', '.join(parameter_names(base.damage, tables=False))}")
    arr = _as_values(field, values)
    _check_shape(field, arr, base.n if element_of(field) == "oscillator" else base.n - 1)
    return Axis(field, arr)


def _as_values(field: str, values: Any) -> np.ndarray:
    try:
        return np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected a list of values to sweep, got {values!r}") from None


def _check_shape(field: str, arr: np.ndarray, size: int) -> None:
    """A flat list of values, or a list of vectors of ``size`` values (one per element)."""
    if arr.ndim == 0 or arr.shape[0] == 0 or arr.ndim > 2 or (arr.ndim == 2 and arr.shape[1] != size):
        raise ValueError(f"{field}: expected a non-empty list of values (or of lists of {size} values), got shape {arr.shape}")


def axis_dim(field: str) -> str | None:
    """The dimension a per-element axis's vectors run over (``FIELD_DIMS``, or a damage parameter's)."""
    return element_of(field) if field.startswith("damage.") else FIELD_DIMS[field]


def _with_value(base: Scene, modules: dict[str, Any], axis: Axis, value: Any) -> dict[str, Any]:
    """The replacements of ``base`` (its fields, or its excitation's and damage's modules, given in
    ``modules``) that set one lane's value of ``axis``."""
    if axis.field in EXCITATION_AXES:
        owner = EXCITATION_AXES[axis.field]
        return {owner: with_parameter(modules[owner], axis.field, float(value))}
    if axis.field.startswith("damage."):
        return {"damage": with_damage_parameter(modules["damage"], axis.field, value if axis.per_element else float(value))}
    return {axis.field: value if axis.per_element else float(value)}


# An axis of up to this many values is checked value by value; a longer one as an array (below).
CHECK_EACH = 64


def _representatives(axis: Axis) -> tuple[np.ndarray, np.ndarray]:
    """The values of ``axis`` that stand for all of it in the checks, and their indices: every
    value of a short axis; of a long one its distinct values if few, else its smallest and largest
    (element by element for a per-element axis). Every check of a Scene on one field is a bound
    on each element (finite, positive, within a range), met by all values if met by these;
    the band's ordering f_lo < f_hi, the one check that ties two elements, is made on every row."""
    values = axis.values
    if len(values) <= CHECK_EACH:
        return values, np.arange(len(values))
    distinct, first = np.unique(values, axis=0, return_index=True)
    if len(distinct) <= CHECK_EACH:
        return distinct, first
    if axis.field == "band":
        return values[[np.argmin(values[:, 0]), np.argmax(values[:, 1])]], np.array([np.argmin(values[:, 0]), np.argmax(values[:, 1])])
    lo, hi = np.min(values, axis=0), np.max(values, axis=0)
    where = np.array([np.argmin(values.reshape(len(values), -1).min(axis=1)), np.argmax(values.reshape(len(values), -1).max(axis=1))])
    return np.stack([lo, hi]), where


def _check(base: Scene, axes: Sequence[Axis]) -> None:
    """Build the base scene with every swept value (each value's own checks and messages), or,
    for a long axis, check it as an array (finite everywhere; the band ordered on every row) and
    build the scene with its representatives (:func:`_representatives`); ValidityWarnings are
    gathered into one."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ValidityWarning)
        for axis in axes:
            flat = axis.values.reshape(len(axis.values), -1)
            bad = np.flatnonzero(~np.all(np.isfinite(flat), axis=1))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"{axis.field}[{i}] of the sweep: {axis.field}: must be finite, got {axis.values[i].tolist()!r}")
            if axis.field == "band":
                bad = np.flatnonzero(~(flat[:, 0] < flat[:, 1]))
                if bad.size:
                    i = int(bad[0])
                    raise ValueError(f"band[{i}] of the sweep: band: expected f_lo < f_hi, got {axis.values[i].tolist()!r}")
            values, where = _representatives(axis)
            for i, value in zip(where, values):
                try:
                    base.replace(**_with_value(base, {f: getattr(base, f) for f in MODULE_FIELDS}, axis, value))
                except ValueError as error:
                    raise ValueError(f"{axis.field}[{int(i)}] of the sweep: {error}") from None
        _check_envelope_rates(base, axes)
    said = sorted({str(w.message) for w in caught if issubclass(w.category, ValidityWarning)})
    if said:
        warnings.warn(f"{len(said)} swept value(s) lie outside the paper's ranges, e.g. {said[0]}", ValidityWarning,
                      stacklevel=caller_stacklevel())


def _check_envelope_rates(base: Scene, axes: Sequence[Axis]) -> None:
    """The one check that ties two excitation parameters (the envelope's rise_rate above its
    decay_rate), on every combination the grid makes of them."""
    swept = {a.field: a.values for a in axes if a.field in ("decay_rate", "rise_rate")}
    if not swept:
        return
    decay = np.asarray(swept.get("decay_rate", [float(base.envelope.decay_rate)]))
    rise = np.asarray(swept.get("rise_rate", [float(base.envelope.rise_rate)]))
    bad = np.argwhere(~(rise[None, :] > decay[:, None]))
    if bad.size:
        i, j = bad[0]
        raise ValueError(f"rise_rate of the sweep: exponentials rise_rate: must exceed decay_rate = {float(decay[i])!r}, got {float(rise[j])!r}")


class Grid:
    """The Cartesian grid of ``axes`` over ``base``: lane i is the grid point of flat index i
    (C order, the first axis slowest)."""

    def __init__(self, base: Scene, axes: dict[str, Any]):
        if not isinstance(base, Scene):
            raise TypeError(f"scene: expected a powerbalance.Scene or a list of them, got {type(base).__name__}")
        self.base = base
        self.axes = [_axis(f, v, base) for f, v in axes.items()]
        _check(base, self.axes)
        self.shape = tuple(len(a.values) for a in self.axes)
        self.size = int(np.prod(self.shape, dtype=np.int64)) if self.axes else 1
        self.n = base.n
        self._base = {f: np.asarray(getattr(base, f)) for f in SCENE_FIELDS}
        self._excitation = {f: getattr(base, f) for f in MODULE_FIELDS}
        self.degrading = base.damage is not None

    def groups(self) -> list[tuple[int, np.ndarray]]:
        """(n, lanes) for each row length: one here."""
        return [(self.n, np.arange(self.size))]

    def index(self, lanes: np.ndarray) -> tuple[np.ndarray, ...]:
        return np.unravel_index(lanes, self.shape) if self.axes else ()

    def values(self, lanes: np.ndarray) -> dict[str, np.ndarray]:
        """Every scene field of ``lanes``, stacked (leading axis: lane), and the excitation's and
        the damage's modules with their parameters stacked the same way."""
        b = len(lanes)
        out = {f: np.broadcast_to(v, (b,) + v.shape).copy() for f, v in self._base.items()}
        out.update({f: _stacked(m, b) for f, m in self._excitation.items()})
        for axis, i in zip(self.axes, self.index(lanes)):
            chosen = axis.values[i]
            if axis.field in EXCITATION_AXES:
                owner = EXCITATION_AXES[axis.field]
                out[owner] = eqx.tree_at(lambda m: getattr(m, axis.field), out[owner], chosen.astype(float))
                continue
            if axis.field.startswith("damage."):
                # one value per element and lane, (b, size), whatever the base parameter's shape
                path = parameter_path(self.base.damage, axis.field)
                size = self.n if element_of(axis.field) == "oscillator" else self.n - 1
                leaf = np.broadcast_to(chosen if axis.per_element else chosen[:, None], (b, size)).astype(float)
                out["damage"] = eqx.tree_at(lambda d: _attribute(d, path), out["damage"], leaf)
                continue
            out[axis.field][:] = chosen if axis.per_element or out[axis.field].ndim == 1 else chosen[:, None]
        return out

    def f_max(self, lanes: np.ndarray) -> np.ndarray:
        return _f_max(self.values(lanes))

    def scene(self, lane: int) -> Scene:
        """Lane ``lane`` as a :class:`Scene` (the base scene with the lane's values)."""
        fields, modules = {}, dict(self._excitation)
        for axis, i in zip(self.axes, self.index(np.array([lane]))):
            change = _with_value(self.base, modules, axis, axis.values[int(i[0])])
            modules.update({k: v for k, v in change.items() if k in MODULE_FIELDS})
            fields.update({k: v for k, v in change.items() if k not in MODULE_FIELDS})
        with warnings.catch_warnings():  # the values were checked, and warned of once, when the grid was made
            warnings.simplefilter("ignore", ValidityWarning)
            return self.base.replace(**fields, **modules)


def _attribute(module: Any, path: tuple[str, ...]) -> Any:
    for name in path:
        module = getattr(module, name)
    return module


def _f_max(values: dict[str, np.ndarray]) -> np.ndarray:
    """The fastest natural frequency (Hz) of each lane."""
    return np.max(np.sqrt(values["stiffness"] / values["mass"]), axis=-1) / (2 * np.pi)


class SceneList:
    """Given scenes, lane i the i-th; lanes of one row length and one kind of excitation
    (:func:`excitation_key`) are solved together."""

    def __init__(self, scenes: Sequence[Scene]):
        scenes = list(scenes)
        if not scenes:
            raise ValueError("scene: the list of scenes is empty")
        for i, s in enumerate(scenes):
            if not isinstance(s, Scene):
                raise TypeError(f"scene[{i}]: expected a powerbalance.Scene, got {type(s).__name__}")
        self.scenes = scenes
        self.axes: list[Axis] = []
        self.shape = (len(scenes),)
        self.size = len(scenes)
        self.n = max(s.n for s in scenes)
        self._values = {f: [np.asarray(getattr(s, f)) for s in scenes] for f in SCENE_FIELDS}
        self._excitation = {f: [getattr(s, f) for s in scenes] for f in MODULE_FIELDS}
        self.degrading = any(s.damage is not None for s in scenes)
        self._n = np.array([s.n for s in scenes])
        keys = [excitation_key(s) for s in scenes]
        distinct = []
        for k in keys:
            if k not in distinct:
                distinct.append(k)
        self._kind = np.array([distinct.index(k) for k in keys])

    def groups(self) -> list[tuple[int, np.ndarray]]:
        """(n, lanes) for each row length and kind of excitation, shortest rows first."""
        out = []
        for n in np.unique(self._n):
            for kind in np.unique(self._kind[self._n == n]):
                out.append((int(n), np.flatnonzero((self._n == n) & (self._kind == kind))))
        return out

    def index(self, lanes: np.ndarray) -> tuple[np.ndarray, ...]:
        return (np.asarray(lanes),)

    def values(self, lanes: np.ndarray) -> dict[str, np.ndarray]:
        out = {f: np.stack([v[i] for i in lanes]) for f, v in self._values.items()}
        for f, modules in self._excitation.items():
            out[f] = jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *[modules[i] for i in lanes])
        return out

    def f_max(self, lanes: np.ndarray) -> np.ndarray:
        return _f_max(self.values(lanes))

    def scene(self, lane: int) -> Scene:
        return self.scenes[lane]


def lanes_of(scene: Scene | Sequence[Scene], axes: dict[str, Any]) -> Grid | SceneList:
    if isinstance(scene, Scene):
        return Grid(scene, axes)
    if axes:
        raise ValueError(f"{next(iter(axes))}: sweep axes apply to one base scene, not to a list of scenes")
    if isinstance(scene, (str, bytes)) or not isinstance(scene, Sequence):
        raise TypeError(f"scene: expected a powerbalance.Scene or a list of them, got {type(scene).__name__}")
    return SceneList(scene)
