"""Damage: which properties of a row degrade with the work done on their elements, and when an
element fails.

An oscillator's stiffness and loss factor follow its internal work, a contact's stiffness and
loss factor its pair's collision work, each through its own :class:`DegradationLaw` (``None``:
constant). An element whose work reaches its capacity W_capacity is marked failed; its damage
index is D = W / W_capacity. ``docs/model.md`` § 14.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._laws import DegradationLaw, _concrete, _numbers, law_from_dict

__all__ = ["Damage", "PROPERTIES", "refuse_damage", "parameter_path", "with_parameter"]

# property: (driven by, lowers only)
PROPERTIES = {
    "stiffness": ("oscillator", True),
    "loss_factor": ("oscillator", False),
    "contact_stiffness": ("contact", True),
    "contact_loss_factor": ("contact", False),
}


def refuse_damage(scene, what: str) -> None:
    """A one-line error where ``what`` does not follow a degrading row (yet): the user chooses
    the undamaged row explicitly instead of receiving its answer silently."""
    if getattr(scene, "damage", None) is not None:
        raise ValueError(f"damage: {what} does not take a scene with damage; simulate and simulate_direct do "
                         f"(for the undamaged row: scene.replace(damage=None))")


def _capacity(name: str, value: Any) -> Array:
    if value is None:
        return jnp.asarray(np.inf)
    if not _concrete(value):
        return jnp.asarray(value, float)
    arr = _numbers(name, value, (0, 1), finite=False)
    if np.any(arr <= 0):
        raise ValueError(f"{name}: expected capacities > 0 (J; inf: never fails), got {arr.tolist()!r}")
    return jnp.asarray(arr)


def _factor_and_slope(law: DegradationLaw | None, work: Array) -> tuple[Array, Array]:
    """(f(W), f′(W)) elementwise; (1, 0) without a law."""
    if law is None:
        return jnp.ones_like(work), jnp.zeros_like(work)
    return jax.jvp(law.factor, (work,), (jnp.ones_like(work),))


class Damage(eqx.Module):
    """The degradation of a scene's elements. ``stiffness``, ``loss_factor``: laws of each
    oscillator's internal work; ``contact_stiffness``, ``contact_loss_factor``: laws of each pair's
    collision work (a law's parameters are scalars or one value per element; ``None``: constant).
    ``capacity`` (per oscillator) and ``contact_capacity`` (per pair), J: the work at which the
    element fails (default inf: never); the damage index is D = W / W_capacity."""

    stiffness: DegradationLaw | None
    loss_factor: DegradationLaw | None
    contact_stiffness: DegradationLaw | None
    contact_loss_factor: DegradationLaw | None
    capacity: Float[Array, " n"]
    contact_capacity: Float[Array, " n-1"]

    def __init__(self, stiffness: DegradationLaw | None = None, loss_factor: DegradationLaw | None = None,
                 contact_stiffness: DegradationLaw | None = None, contact_loss_factor: DegradationLaw | None = None,
                 capacity: Any = None, contact_capacity: Any = None):
        for name, law in (("stiffness", stiffness), ("loss_factor", loss_factor),
                          ("contact_stiffness", contact_stiffness), ("contact_loss_factor", contact_loss_factor)):
            if law is not None and not isinstance(law, DegradationLaw):
                raise ValueError(f"damage.{name}: expected a degradation law (ExponentialLaw, TabulatedLaw) or None, got {law!r}")
            if law is not None and _concrete(jax.tree.leaves(law)[0]):
                law.check(f"damage.{name}", PROPERTIES[name][1])
        self.stiffness, self.loss_factor = stiffness, loss_factor
        self.contact_stiffness, self.contact_loss_factor = contact_stiffness, contact_loss_factor
        self.capacity = _capacity("damage.capacity", capacity)
        self.contact_capacity = _capacity("damage.contact_capacity", contact_capacity)

    def check_row(self, n: int) -> None:
        """Refuse, by name, a law or capacity given for a number of elements other than the row's."""
        for name, (element, _) in PROPERTIES.items():
            law = getattr(self, name)
            size = None if law is None else law.size()
            want = n if element == "oscillator" else n - 1
            if size is not None and size != want:
                raise ValueError(f"damage.{name}: parameters for {size} elements, the row has {want} {element}s")
        for name, want in (("capacity", n), ("contact_capacity", n - 1)):
            shape = np.shape(getattr(self, name))
            if shape and shape[0] != want:
                raise ValueError(f"damage.{name}: {shape[0]} values, the row has {want} "
                                 f"{'oscillators' if name == 'capacity' else 'pairs'}")

    # -- the degraded properties ---------------------------------------------------------------
    def oscillator_factors(self, internal_work: Float[Array, " n"]) -> tuple[Array, Array, Array]:
        """(f_k, f_k′, f_η) of every oscillator at its internal work (f′ in 1/J)."""
        f_k, slope = _factor_and_slope(self.stiffness, internal_work)
        f_eta, _ = _factor_and_slope(self.loss_factor, internal_work)
        return f_k, slope, f_eta

    def contact_factors(self, collision_work: Float[Array, " n-1"]) -> tuple[Array, Array]:
        """(f_kc, f_ηc) of every contact at its pair's collision work."""
        return _factor_and_slope(self.contact_stiffness, collision_work)[0], _factor_and_slope(
            self.contact_loss_factor, collision_work)[0]

    def degraded(self, scene, internal_work: Float[Array, " n"], collision_work: Float[Array, " n-1"]):
        """The scene with every property at its factor (the excitation untouched)."""
        f_k, _, f_eta = self.oscillator_factors(internal_work)
        f_kc, f_etac = self.contact_factors(collision_work)
        return eqx.tree_at(
            lambda s: (s.stiffness, s.loss_factor, s.contact_stiffness, s.contact_loss_factor), scene,
            (scene.stiffness * f_k, scene.loss_factor * f_eta, scene.contact_stiffness * f_kc,
             scene.contact_loss_factor * f_etac))

    # -- damage indices ------------------------------------------------------------------------
    def index(self, internal_work: Float[Array, "... n"]) -> Float[Array, "... n"]:
        """D = W_int / W_capacity of every oscillator (0 where the capacity is infinite)."""
        return internal_work / self.capacity

    def contact_index(self, collision_work: Float[Array, "... n-1"]) -> Float[Array, "... n-1"]:
        """D = W_c / W_capacity of every contact."""
        return collision_work / self.contact_capacity

    # -- scene files ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in PROPERTIES:
            law = getattr(self, name)
            if law is not None:
                out[name] = law.to_dict()
        for name in ("capacity", "contact_capacity"):
            value = np.asarray(getattr(self, name))
            if np.any(np.isfinite(value)):
                out[name] = value.tolist()
        return out

    @classmethod
    def from_dict(cls, table: Any) -> "Damage":
        """The ``[damage]`` table of a scene file: a sub-table per degrading property
        (``[damage.stiffness]`` with ``law = "exponential"`` …) and the capacities."""
        if not isinstance(table, dict):
            raise ValueError(f"damage: expected a table, got {table!r}")
        known = set(PROPERTIES) | {"capacity", "contact_capacity"}
        unknown = set(table) - known
        if unknown:
            raise ValueError(f"damage: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")
        laws = {name: law_from_dict(f"damage.{name}", table[name]) for name in PROPERTIES if name in table}
        return cls(**laws, capacity=table.get("capacity"), contact_capacity=table.get("contact_capacity"))


# a law's parameters by the names sweeps and sensitivities give them: damage.<property>.<name>
LAW_PARAMETERS = {"loss": "loss", "reference_work": "reference_work", "factor": "factors"}


def parameter_path(damage: Damage | None, name: str) -> tuple[str, ...] | None:
    """The attribute path inside ``damage`` of a parameter named ``damage.capacity``,
    ``damage.contact_capacity`` or ``damage.<property>.<loss|reference_work|factor>`` (None: not
    a parameter of these laws, or no damage)."""
    parts = name.split(".")
    if damage is None or parts[0] != "damage":
        return None
    if len(parts) == 2 and parts[1] in ("capacity", "contact_capacity"):
        return (parts[1],)
    if len(parts) == 3 and parts[1] in PROPERTIES and parts[2] in LAW_PARAMETERS:
        law = getattr(damage, parts[1])
        if law is not None and hasattr(law, LAW_PARAMETERS[parts[2]]):
            return (parts[1], LAW_PARAMETERS[parts[2]])
    return None


def parameter_names(damage: Damage | None, tables: bool = True) -> list[str]:
    """Every parameter name of ``damage`` (:func:`parameter_path`); ``tables=False`` leaves out
    the tabulated laws' factors (a table is not one value per element)."""
    if damage is None:
        return []
    names = [f"damage.{p}.{k}" for p in PROPERTIES for k in LAW_PARAMETERS if (tables or k != "factor")
             and parameter_path(damage, f"damage.{p}.{k}") is not None]
    return names + ["damage.capacity", "damage.contact_capacity"]


def element_of(name: str) -> str:
    """What the entries of a damage parameter run over: ``"oscillator"`` or ``"pair"``."""
    prop = name.split(".")[1]
    return "oscillator" if prop == "capacity" or PROPERTIES.get(prop, ("contact",))[0] == "oscillator" else "pair"


def with_parameter(damage: Damage, name: str, value: Any) -> Damage:
    """``damage`` with the parameter ``name`` (:func:`parameter_path`) set to ``value`` (a scalar
    for every element, or one per element), every law and capacity rebuilt through its
    constructor, so a value gets the checks and messages of a new Damage."""
    path = parameter_path(damage, name)
    if path is None:
        raise ValueError(f"{name}: not a parameter of this scene's damage; its parameters: {', '.join(parameter_names(damage))}")
    fields = {p: getattr(damage, p) for p in PROPERTIES}
    fields["capacity"], fields["contact_capacity"] = damage.capacity, damage.contact_capacity
    if len(path) == 1:
        fields[path[0]] = value
    else:
        law = fields[path[0]]
        given = {"loss": law.loss, "reference_work": law.reference_work} if hasattr(law, "loss") else {"work": law.work, "factor": law.factors}
        given["factor" if path[1] == "factors" else path[1]] = value
        try:
            fields[path[0]] = type(law)(**given)
        except ValueError as error:
            raise ValueError(f"damage.{path[0]}.{error}") from None
    return Damage(**fields)
