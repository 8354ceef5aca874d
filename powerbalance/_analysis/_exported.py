"""Solves kept on disk as exported programs (``jax.export``), so that a new process skips tracing.

JAX's persistent compilation cache (the command line's, ``_cli.cache_dir``) keeps the *compiled*
solve, but every new process still traces the whole integrator in Python before it can look the
compiled program up: 1.0–1.7 s of a warm ``powerbalance run`` (``benchmarks/startup.py``). This
module keeps the traced program itself, serialised by ``jax.export``, beside that cache. A solve
whose program is on disk deserialises it (milliseconds) and calls it; XLA then loads the compiled
executable from the compilation cache as before.

An entry is keyed by everything the traced program depends on: the versions of JAX, jaxlib,
diffrax, equinox, lineax, optimistix, NumPy and SciPy, the backend and precision settings, a
digest of this package's own source files (an edited source never loads a stale program),
equinox's error mode, the solve's :class:`Config` and the structure, shapes and dtypes of its
inputs with each module's full class name (the scene's excitation and damage kinds are
structure). Inputs holding a class from outside the package (a user's own ``pb.Spectrum``
subclass: code the digest does not cover) are never stored, nor inputs with a static value
whose repr is not the whole value (a NumPy array, an object's address: :func:`_plain`). Only the successful, non-stiff case
is served from disk: a program that reports a solver failure, or an automatic solve that wants
its implicit stage, returns ``None`` and the caller takes the traced path, which reproduces the
diagnosis (and compiles the implicit stage) exactly as without the store; a stiff scene thus
runs its explicit stage twice (milliseconds warm, a second compile cold). An unreadable entry, or
one that will not run, is replaced (one whose call ran out of memory is kept: the traced path
meets the same limit and says so); a program that cannot be exported (a host callback:
equinox's runtime checks under ``EQX_ON_ERROR=raise``) is simply never stored. Nothing in the
store can stop a solve. Entries are never evicted: each version or source edit adds its own.

:func:`served` does the same for any traceable function of arrays and modules whose failures
are outputs like any other: the pounding statistics (``separation``, ``pounding_probability``)
and the stationary solve (``steady_state``).

The store is off unless :func:`use_store` names a folder: the library never writes outside what it
is told; the command line turns it on with its compilation cache.
"""

from __future__ import annotations

import functools
import hashlib
import io
import os
import pickle
import tempfile
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["call_stored", "served", "solve_stored", "store", "use_store"]

_STORE: list[str | None] = [None]
_UNEXPORTABLE: set[str] = set()  # keys whose program could not be exported in this process
_LOADED: dict[str, Any] = {}  # path -> (Exported, structures), read once per process (its call keeps its compiled program)
_FOLDERS = ("powerbalance", "solvers")  # the sources the traced programs are made of


def use_store(path: str | None) -> None:
    """Keep exported solves in the folder ``path`` (made if missing); ``None`` turns the store off.
    Programs with host callbacks cannot be exported, and equinox's runtime checks are host
    callbacks under its default ``EQX_ON_ERROR=raise``: the store serves nothing unless that is
    set to ``"nan"`` (as the command line does, ``_cli._use_cache``)."""
    if path is not None:
        os.makedirs(path, exist_ok=True)
    _STORE[0] = path


def store() -> str | None:
    """The folder of the exported solves, or ``None`` (off, the library's default)."""
    return _STORE[0]


@functools.cache
def source_digest() -> str:
    """SHA-256 over the relative paths and bytes of every ``.py`` file of the package and the
    solvers, in sorted order: any edit gives new keys."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    digest = hashlib.sha256()
    for folder in _FOLDERS:
        for base, dirs, files in os.walk(os.path.join(root, folder)):
            dirs.sort()
            for name in sorted(files):
                if name.endswith(".py"):
                    path = os.path.join(base, name)
                    digest.update(os.path.relpath(path, root).encode())
                    with open(path, "rb") as f:
                        digest.update(hashlib.sha256(f.read()).digest())
    return digest.hexdigest()


def _dtype(x) -> np.dtype:
    return x.dtype if hasattr(x, "dtype") else np.asarray(x).dtype


def _host_checks() -> bool:
    """Whether equinox's runtime checks are host callbacks (``EQX_ON_ERROR=raise``, set by the
    user): such a program cannot be exported, so none is tried (the command line sets "nan")."""
    import equinox._errors as errors

    return getattr(errors, "EQX_ON_ERROR", None) == "raise"


# The packages whose code a traced program is made of, besides JAX and this package's own sources.
_PACKAGES = ("diffrax", "equinox", "lineax", "optimistix", "numpy", "scipy")
# Node types of an input tree the key may name: the containers, and the package's own modules.
_OWN = ("powerbalance.", "solvers.")


def _node_types(tree) -> list[type]:
    data = tree.node_data()
    if data is None:  # a leaf
        return []
    return [data[0]] + [t for child in tree.children() for t in _node_types(child)]


def _plain(value) -> bool:
    """Whether ``value`` (a node's static data) is written out whole by ``repr``: numbers, strings,
    None, classes, equinox's marker of a dynamic field, and tuples and lists of these. NumPy
    shortens a long array's repr and an object's default repr is its address, so a key holding
    either could match other values (a scene's record) or never match again."""
    if value is None or isinstance(value, (bool, int, float, str, type)) or value is _sentinel():
        return True
    return isinstance(value, (tuple, list)) and all(_plain(v) for v in value)


def _static_plain(tree) -> bool:
    data = tree.node_data()
    if data is None:  # a leaf
        return True
    return _plain(data[1]) and all(_static_plain(child) for child in tree.children())


def _storable(in_tree, types: list[type] | None = None) -> bool:
    """Whether every module of the inputs (``types``: their node types, if already walked) is one
    of the package's own (a user's subclass of ``pb.Spectrum``, say, is code the source digest
    does not cover) and every static value is :func:`_plain` (the key holds its repr); otherwise
    the call is traced."""
    types = _node_types(in_tree) if types is None else types
    own = all(t in (tuple, list, dict, type(None)) or t.__module__.startswith(_OWN) for t in types)
    return own and _static_plain(in_tree)


@functools.cache
def _versions() -> str:
    from importlib import metadata

    import jaxlib

    found = [jax.__version__, jaxlib.__version__]
    for name in _PACKAGES:
        try:
            found.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            found.append(f"{name} -")
    return " ".join(found)


def _key(tag: str, config, in_tree, types: list[type], leaves) -> str:
    import equinox._errors as errors

    parts = [
        _versions(), jax.default_backend(), str(jax.config.jax_enable_x64), str(jax.config.jax_default_matmul_precision),
        source_digest(), str(getattr(errors, "EQX_ON_ERROR", "")), tag, repr(config), str(in_tree),
        " ".join(f"{t.__module__}.{t.__qualname__}" for t in types),
        repr([(np.shape(x), str(_dtype(x))) for x in leaves]),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:40]


def _solve_program(config, in_tree, trees: dict):
    """The traceable solve of :mod:`._program` with flat inputs and plain containers out (what an
    exported program can carry): the bound model's and the states' leaves, the Outcome's arrays,
    the solver's result code and, for an automatic solve's explicit stage, whether it stopped to
    switch to the implicit method. Tracing it records the tree structures of the bound model and
    of its state in ``trees``, so that a served call can rebuild them without binding the model
    (the second-moment model's binding alone traces its input quadrature: 0.5 s)."""
    from solvers.auto import needs_implicit

    from ._program import solve_traced

    def solve(*leaves):
        model, out = solve_traced(*jax.tree_util.tree_unflatten(in_tree, leaves), config=config)
        trees["model"], trees["state"] = jax.tree_util.tree_structure(model), jax.tree_util.tree_structure(out.ys)
        return {
            "model": jax.tree_util.tree_leaves(model),
            "ts": out.ts,
            "ys": jax.tree_util.tree_leaves(out.ys),
            "code": jnp.asarray(out.result._value),
            "stats": out.stats,
            "t_reached": out.t_reached,
            "y_reached": jax.tree_util.tree_leaves(out.y_reached),
            "finite": out.finite,
            "margin": out.margin,
            "saved_margin": [] if out.saved_margin is None else [out.saved_margin],
            "implicit": needs_implicit(out.carry) if config.stage == "explicit" else jnp.asarray(False),
        }

    return solve


# An entry is one pickle: the serialised program and the two tree structures. Equinox marks a
# module's dynamic fields in a structure with a sentinel that must come back as itself.
def _sentinel():
    from equinox._module._flatten import MISSING

    return MISSING


class _Pickler(pickle.Pickler):
    def persistent_id(self, obj):
        return "equinox-missing" if obj is _sentinel() else None


class _Unpickler(pickle.Unpickler):
    def persistent_load(self, pid):
        if pid != "equinox-missing":
            raise pickle.UnpicklingError(f"unknown persistent id {pid!r}")
        return _sentinel()


def _load(path: str):
    """``(exported, trees)`` from the entry at ``path``, or ``None``
    (missing, or unreadable: then it is traced again and replaced). The store is the user's own
    cache, trusted as JAX trusts its compilation cache beside it."""
    from jax import export

    try:
        with open(path, "rb") as f:
            entry = _Unpickler(f).load()
        return export.deserialize(bytearray(entry["program"])), entry["trees"]
    except Exception:  # missing, truncated or foreign, or naming a class that has moved
        return None


def _save(path: str, entry) -> None:
    """Write ``entry`` at ``path`` atomically (a temporary file beside it, then renamed), readable
    as the user's other files are; nothing that goes wrong here stops the solve: an entry that
    cannot be written or pickled only costs the next run its tracing."""
    exported, trees = entry
    temporary = None
    try:
        buffer = io.BytesIO()
        _Pickler(buffer).dump({"program": bytes(exported.serialize()), "trees": trees})
        with tempfile.NamedTemporaryFile(dir=os.path.dirname(path), prefix=".tmp-", delete=False) as f:
            temporary = f.name
            f.write(buffer.getvalue())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, path)
        temporary = None
    except Exception:
        pass
    finally:
        if temporary is not None:
            try:
                os.unlink(temporary)
            except OSError:
                pass


def _export(program, leaves):
    """``(exported, trees)``: the program ``program(trees)`` (a function of the flat leaves,
    which records what its caller needs to rebuild in ``trees``) traced and exported, or
    ``None`` if it holds a host callback."""
    from jax import export

    trees: dict = {}
    try:
        exported = export.export(jax.jit(program(trees)))(*[jax.ShapeDtypeStruct(np.shape(x), _dtype(x)) for x in leaves])
    except Exception:  # a host callback ("serialization of host_callbacks is not yet implemented"), or a
        return None  # custom call without a compatibility guarantee: traced as without the store
    return exported, trees


def _transient(error: BaseException) -> bool:
    """Whether a stored program's call failed for want of memory (the traced path then meets the
    same limit and reports it), not because of the entry."""
    text = str(error)
    return isinstance(error, MemoryError) or "RESOURCE_EXHAUSTED" in text or "Out of memory" in text


def call_stored(tag: str, config, args, program):
    """``(outputs on the host, trees)`` of the stored program of ``args`` (a pytree of arrays and
    modules; its structure, shapes and dtypes are part of the key, with ``tag`` and ``config``),
    exported first from ``program(in_tree, trees)`` (a function of ``args``'s flat leaves that
    returns plain containers of arrays) if it is not on disk; ``None`` where the store is off or
    the program cannot be exported."""
    folder = store()
    if folder is None or _host_checks():
        return None
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):  # under a transformation: its own trace
        return None
    types = _node_types(in_tree)
    if not _storable(in_tree, types):
        return None
    key = _key(tag, config, in_tree, types, leaves)
    if key in _UNEXPORTABLE:
        return None
    path = os.path.join(folder, key + ".jaxexport")
    entry = _LOADED.get(path)
    if entry is None:
        entry = _load(path)
    if entry is None:
        entry = _export(lambda trees: program(in_tree, trees), leaves)
        if entry is None:
            _UNEXPORTABLE.add(key)
            return None
        _save(path, entry)
    exported, trees = entry
    try:
        # on the host at once: the caller's slicing and summing then runs in NumPy, not as eager
        # JAX operations that each compile (or load) a program of their own
        out = jax.device_get(exported.call(*leaves))
    except Exception as error:  # an entry that deserialised but does not run here: dropped, traced again
        _LOADED.pop(path, None)
        _UNEXPORTABLE.add(key)
        if not _transient(error):  # out of memory says nothing about the entry: it stays for the next run
            try:
                os.unlink(path)
            except OSError:
                pass
        return None
    _LOADED[path] = entry
    return out, trees


def served(tag: str, fn, args: dict, static: dict | None = None):
    """``fn(**args, **static)``, from the stored program where the store is on (exported and
    stored first if missing: a new process then skips the tracing), else ``fn`` called as it is
    (traced or jitted as always): the same numbers either way. ``args``: the arrays and modules
    (their structure, shapes and dtypes part of the key); ``static``: the hashable options,
    repr'd into the key. For programs that cannot fail in a way the caller must diagnose from
    diffrax's objects (the statistics of the contact-free row, the stationary solve: their
    status is an output like any other). Served outputs are NumPy arrays (on the host), traced
    ones JAX arrays: callers read either."""
    static = static or {}
    for name, value in static.items():  # repr'd into the key: only values whose repr is their value
        if type(value) not in (int, float, str, bool, type(None)):
            raise TypeError(f"served: static option {name!r} must be an int, float, str, bool or None, got {type(value).__name__}")

    def program(in_tree, trees):
        def run(*leaves):
            flat, trees["out"] = jax.tree_util.tree_flatten(fn(**jax.tree_util.tree_unflatten(in_tree, leaves), **static))
            return flat

        return run

    found = call_stored(tag, tuple(sorted(static.items())), args, program)
    if found is None:
        return fn(**args, **static)
    out, trees = found
    return jax.tree_util.tree_unflatten(trees["out"], out)


def solve_stored(values, widths, ts, rtol, atol, energy0, phase0, *, config) -> tuple[Any, Any] | None:
    """``_program.solve_scene``'s ``(model, Outcome)`` from the exported program on disk (exported
    and stored first if missing), or ``None`` where the store is off or the caller must take the
    traced path: the solver failed (its diagnosis needs diffrax's objects), or an automatic solve
    stiffened. The Outcome's ``result`` is ``None`` (the solve succeeded), it has no carry, and
    its arrays (and the bound model's) are NumPy arrays."""
    if config.stage == "resume":
        return None
    from ._program import Outcome

    served = call_stored("solve", config, (values, widths, ts, rtol, atol, energy0, phase0),
                         lambda in_tree, trees: _solve_program(config, in_tree, trees))
    if served is None:
        return None
    out, trees = served
    if int(out["code"]) != 0 or bool(out["implicit"]):
        return None
    model_tree, state_tree = trees["model"], trees["state"]
    model = jax.tree_util.tree_unflatten(model_tree, out["model"])
    outcome = Outcome(
        ts=out["ts"], ys=jax.tree_util.tree_unflatten(state_tree, out["ys"]), result=None, stats=out["stats"],
        t_reached=out["t_reached"], y_reached=jax.tree_util.tree_unflatten(state_tree, out["y_reached"]),
        finite=out["finite"], margin=out["margin"], saved_margin=out["saved_margin"][0] if out["saved_margin"] else None,
    )
    return model, outcome

