"""Scenes from TOML files and the built-in presets (paper §5)."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from ._scene import Scene

__all__ = ["load_scene", "parse_scene", "preset", "preset_names"]

# TOML table -> {TOML key: Scene field}
_SCHEMA: dict[str, dict[str, str]] = {
    "oscillators": {"mass": "mass", "stiffness": "stiffness", "loss_factor": "loss_factor", "n": "n"},
    "contacts": {
        "gap": "gap",
        "stiffness": "contact_stiffness",
        "loss_factor": "contact_loss_factor",
    },
    "excitation": {"psd": "psd", "band": "band", "wave_speed": "wave_speed"},
}
_REQUIRED = {
    "oscillators": ("mass", "stiffness", "loss_factor"),
    "contacts": ("gap", "stiffness", "loss_factor"),
    "excitation": ("psd", "band", "wave_speed"),
}


def parse_scene(data: dict[str, Any], default_name: str = "scene") -> Scene:
    """Build a :class:`Scene` from the TOML schema as a dict; unknown or missing keys raise."""
    unknown = set(data) - {"name", *_SCHEMA}
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} at the top level; allowed: name, {', '.join(_SCHEMA)}")
    kwargs: dict[str, Any] = {"name": data.get("name", default_name)}
    if not isinstance(kwargs["name"], str):
        raise ValueError(f"name: expected a string, got {kwargs['name']!r}")
    for table, keys in _SCHEMA.items():
        section = data.get(table)
        if not isinstance(section, dict):
            raise ValueError(f"[{table}]: missing table (needs {', '.join(_REQUIRED[table])})")
        unknown = set(section) - set(keys)
        if unknown:
            raise ValueError(f"[{table}]: unknown key(s) {sorted(unknown)}; allowed: {', '.join(keys)}")
        for key in _REQUIRED[table]:
            if key not in section:
                raise ValueError(f"[{table}] {key}: missing")
        for key, value in section.items():
            if isinstance(value, bool) or (
                key != "n" and not isinstance(value, (int, float, list))
            ):
                raise ValueError(f"[{table}] {key}: expected a number or a list of numbers, got {value!r}")
            if isinstance(value, list):
                for i, item in enumerate(value):
                    if isinstance(item, bool) or not isinstance(item, (int, float)):
                        raise ValueError(f"[{table}] {key}[{i}]: expected a number, got {item!r}")
            kwargs[keys[key]] = value
    return Scene(**kwargs)


def load_scene(path: str | Path) -> Scene:
    """Read a scene from a TOML file (schema in the README and ``docs/model.md``)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark, as some editors write, is not TOML
    except OSError as e:
        raise ValueError(f"scene file {str(path)!r}: {e.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"scene file {str(path)!r}: invalid TOML: {e}") from None
    return parse_scene(data, default_name=path.stem)


def preset_names() -> list[str]:
    """Names of the built-in scenes."""
    files = resources.files("powerbalance").joinpath("scenes").iterdir()
    order = ["reference", "narrow_gap", "soft_contact", "low_contact_damping"]
    names = sorted((f.name[:-5] for f in files if f.name.endswith(".toml")), key=lambda s: (s not in order, order.index(s) if s in order else 0, s))
    return names


def preset(name: str) -> Scene:
    """A built-in scene: ``reference`` (§5.1), ``narrow_gap`` (§5.2), ``soft_contact`` (§5.3),
    ``low_contact_damping`` (§5.4)."""
    names = preset_names()
    if name not in names:
        raise ValueError(f"preset: unknown name {name!r}; known: {', '.join(names)}")
    text = resources.files("powerbalance").joinpath("scenes", f"{name}.toml").read_text()
    return parse_scene(tomllib.loads(text), default_name=name)
