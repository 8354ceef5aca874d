"""Where a sweep's chunks go: into memory (one ``xarray.Dataset`` at the end) or into a Zarr store
as each chunk finishes (the store's metadata written first, each chunk's lanes at their grid
points), and the other file formats written from the finished Dataset (netCDF, CSV)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ._lanes import FIELD_DIMS, Grid, axis_dim

__all__ = ["MemorySink", "ZarrSink", "write_file", "UNITS"]

UNITS = {
    "mass": "kg", "stiffness": "N/m", "loss_factor": "1", "gap": "m", "contact_stiffness": "N/m",
    "contact_loss_factor": "1", "psd": "(m/s^2)^2/Hz", "band": "Hz", "wave_speed": "m/s",
    # the excitation's parameters (_lanes.EXCITATION_AXES)
    "ground_frequency": "Hz", "ground_damping": "1", "high_pass_frequency": "Hz", "high_pass_damping": "1",
    "rise": "s", "hold": "s", "decay": "s", "decay_rate": "1/s", "rise_rate": "1/s",
}


def unit_of(field: str) -> str:
    """The units of a swept field (a damage law's loss is a fraction; its reference work and the
    capacities are joules)."""
    if field.startswith("damage."):
        return "1" if field.endswith(".loss") else "J"
    return UNITS[field]

# name -> (extra dims without time, with time, units, long name)
_FLOAT_VARIABLES = {
    "collision_work": (("pair",), ("time", "pair"), "J", "work done in the collisions of each pair, from t = 0"),
    "internal_work": (("oscillator",), ("time", "oscillator"), "J", "work done inside each oscillator (its damping), from t = 0"),
    "input_work": (("oscillator",), ("time", "oscillator"), "J", "work done on each oscillator by the ground motion, from t = 0"),
    "final_energy": (("oscillator",), ("oscillator",), "J", "energy of each oscillator at t1"),
    "energy": (None, ("time", "oscillator"), "J", "energy of each oscillator"),
    "total_collision_work": ((), (), "J", "collision work of the row at t1"),
    "balance_error": ((), ("time",), "J", "input work - (stored energy change + internal work + collision work + released work)"),
}
# a degrading sweep's (docs/model.md § 14): zero in its lanes without damage
_DAMAGE_VARIABLES = {
    "released_work": (("oscillator",), ("time", "oscillator"), "J", "stored energy released by softening stiffnesses, from t = 0"),
    "damage_index": (("oscillator",), ("time", "oscillator"), "1", "internal work over the oscillator's capacity (failed at 1)"),
    "contact_damage_index": (("pair",), ("time", "pair"), "1", "collision work over the contact's capacity (failed at 1)"),
}
_INT_VARIABLES = {
    "steps": "accepted steps of the adaptive solve",
    "rejected_steps": "rejected steps of the adaptive solve",
    "stiff_steps": "accepted steps taken by the implicit method (solver='auto')",
    "status": "0 reached t1; 1 step budget spent; 2 solver failed; 3 not finite; 4 left the model's domain",
    "chunk": "the vmapped chunk the scene was solved in",
}


def _lane_dims(lanes) -> tuple[list[str], dict[str, Any]]:
    """The dimensions and coordinates of the lanes: one per grid axis, or `scene`."""
    if isinstance(lanes, Grid):
        dims, coords = [], {}
        for axis in lanes.axes:
            dims.append(axis.field)
            attrs = {"units": unit_of(axis.field)}
            if axis.per_element:
                coords[axis.field] = (axis.field, np.arange(len(axis.values)), {"long_name": f"index of the swept {axis.field} vector"})
                coords[f"{axis.field}_values"] = ((axis.field, axis_dim(axis.field)), axis.values, attrs)
            else:
                coords[axis.field] = (axis.field, axis.values, attrs)
        return dims, coords
    names = np.array([s.name for s in lanes.scenes], dtype=object)
    return ["scene"], {"scene": ("scene", np.arange(lanes.size)), "name": ("scene", names.astype(str)),
                       "n": ("scene", np.array([s.n for s in lanes.scenes]))}


def _values(out: dict[str, np.ndarray], name: str, timed: bool) -> np.ndarray:
    if name.startswith("grad_"):
        return out[name]
    if name == "final_energy":
        return out["energy"][:, -1]
    if name == "total_collision_work":
        return np.sum(out["collision_work"][:, -1], axis=-1)
    if name in _DAMAGE_VARIABLES and name not in out:  # a group of lanes without damage
        value = np.zeros_like(out["collision_work" if name == "contact_damage_index" else "internal_work"], dtype=float)
    else:
        value = out[name]
    return value if timed or name in _INT_VARIABLES else value[:, -1]


def _extra_shape(dims: tuple[str, ...], n: int, n_save: int | None) -> tuple[int, ...]:
    size = {"pair": n - 1, "oscillator": n, "time": n_save or 0, "band_edge": 2}
    return tuple(size[d] for d in dims)


def _variables(n_save: int | None, gradients: tuple[str, ...] = (), degrading: bool = False):
    timed = n_save is not None
    for f in gradients:
        dim = FIELD_DIMS[f]
        units = UNITS[f]
        yield f"grad_{f}", (() if dim is None else (dim,)), np.float64, {
            "units": f"J/({units})" if units != "1" else "J",
            "long_name": f"derivative of the total collision work at t1 with respect to {f}",
        }
    floats = {**_FLOAT_VARIABLES, **(_DAMAGE_VARIABLES if degrading else {})}
    for name, (plain, with_time, units, long_name) in floats.items():
        dims = with_time if timed else plain
        if dims is None:
            continue
        yield name, dims, np.float64, {"units": units, "long_name": long_name}
    for name, long_name in _INT_VARIABLES.items():
        attrs = {"long_name": long_name}
        if name == "status":
            attrs.update(flag_values=np.arange(5, dtype=np.int64), flag_meanings="reached_t1 step_budget_spent solver_failed not_finite left_domain")
        yield name, (), np.int64, attrs


def _padded(value: np.ndarray, dims: tuple[str, ...], n: int, n_max: int) -> np.ndarray:
    """A group's values (row length n) in the Dataset's layout (n_max), padded with NaN."""
    if n == n_max or not any(d in ("pair", "oscillator") for d in dims):
        return value
    shape = list(value.shape)
    pads = [(0, 0)] * value.ndim
    for k, d in enumerate(dims):
        if d in ("pair", "oscillator"):
            full = n_max - 1 if d == "pair" else n_max
            pads[1 + k] = (0, full - shape[1 + k])
    return np.pad(value, pads, constant_values=np.nan)


def _coords(lanes, n_save: int | None, t1s: np.ndarray) -> dict[str, Any]:
    _, coords = _lane_dims(lanes)
    coords = dict(coords)
    coords["oscillator"] = ("oscillator", np.arange(1, lanes.n + 1))
    coords["pair"] = ("pair", np.arange(1, lanes.n), {"long_name": "pair r joins oscillators r and r + 1"})
    if n_save is not None:
        coords["time"] = ("time", float(t1s[0]) * np.linspace(0.0, 1.0, n_save), {"units": "s"})
    return coords


class MemorySink:
    """Every lane's values in NumPy arrays (leading axis: lane), a Dataset at the end."""

    def __init__(self, lanes, n_save: int | None, output: str | None, t1s: np.ndarray, gradients: tuple[str, ...] = ()):
        self.lanes, self.n_save = lanes, n_save
        self.arrays: dict[str, np.ndarray] = {}
        self.meta: dict[str, tuple] = {}
        for name, dims, dtype, attrs in _variables(n_save, gradients, getattr(lanes, "degrading", False)):
            shape = (lanes.size,) + _extra_shape(dims, lanes.n, n_save)
            self.arrays[name] = np.full(shape, np.nan) if dtype == np.float64 else np.full(shape, -1, dtype=np.int64)
            self.meta[name] = (dims, attrs)

    def write(self, ids: np.ndarray, n: int, out: dict[str, np.ndarray]) -> None:
        for name, arr in self.arrays.items():
            dims = self.meta[name][0]
            arr[ids] = _padded(_values(out, name, self.n_save is not None), dims, n, self.lanes.n)

    def finish(self, t1s: np.ndarray, attrs: dict[str, Any]):
        import xarray as xr

        lane_dims, _ = _lane_dims(self.lanes)
        shape = self.lanes.shape
        data = {}
        for name, arr in self.arrays.items():
            dims, vattrs = self.meta[name]
            data[name] = (tuple(lane_dims) + dims, arr.reshape(shape + arr.shape[1:]), vattrs)
        return xr.Dataset(data, coords=_coords(self.lanes, self.n_save, t1s), attrs=attrs)


class ZarrSink:
    """A Zarr store laid out as the Dataset, written chunk by chunk (``xarray.open_zarr`` reads
    it, lazily, at the end)."""

    # lanes per stored chunk along the lane dimensions (the per-pair, per-oscillator and time
    # dimensions are stored whole)
    LANES_PER_CHUNK = 4096

    def __init__(self, lanes, n_save: int | None, output: str, t1s: np.ndarray, gradients: tuple[str, ...] = ()):
        try:
            import dask.array as da
            import zarr
        except ImportError:
            raise ImportError("output: a .zarr store needs dask and zarr (pip install 'powerbalance[scale]')") from None
        import xarray as xr

        self.lanes, self.n_save, self.path = lanes, n_save, str(output)
        lane_dims, _ = _lane_dims(lanes)
        lane_chunks = _lane_chunks(lanes.shape, self.LANES_PER_CHUNK)
        data, self.meta = {}, {}
        for name, dims, dtype, attrs in _variables(n_save, gradients, getattr(lanes, "degrading", False)):
            extra = _extra_shape(dims, lanes.n, n_save)
            fill = np.nan if dtype == np.float64 else -1
            data[name] = (tuple(lane_dims) + dims, da.full(lanes.shape + extra, fill, dtype=dtype, chunks=lane_chunks + extra), attrs)
            self.meta[name] = dims
        # the layout, coordinates and fill values first (lazily, chunk by chunk), then each
        # finished chunk's lanes at their grid points
        xr.Dataset(data, coords=_coords(lanes, n_save, t1s)).to_zarr(self.path, mode="w", consolidated=False)
        self.group = zarr.open_group(self.path, mode="r+")

    def write(self, ids: np.ndarray, n: int, out: dict[str, np.ndarray]) -> None:
        index = self.lanes.index(ids)
        for name, dims in self.meta.items():
            value = _padded(_values(out, name, self.n_save is not None), dims, n, self.lanes.n)
            extra = value.shape[1:]
            grids = np.meshgrid(np.arange(len(ids)), *[np.arange(e) for e in extra], indexing="ij")
            coords = tuple(np.asarray(i)[grids[0]] for i in index) + tuple(grids[1:])
            self.group[name].vindex[tuple(c.ravel() for c in coords)] = value.ravel()

    def finish(self, t1s: np.ndarray, attrs: dict[str, Any]):
        import xarray as xr

        self.group.attrs.update({k: (v if not isinstance(v, np.generic) else v.item()) for k, v in attrs.items()})
        return xr.open_zarr(self.path, consolidated=False)


def _lane_chunks(shape: tuple[int, ...], most: int) -> tuple[int, ...]:
    """Stored chunks along the lane dimensions of at most ``most`` lanes, the last axes whole
    first (C order)."""
    chunks, left = [], most
    for size in reversed(shape):
        c = max(1, min(size, left))
        chunks.append(c)
        left = max(1, left // c)
    return tuple(reversed(chunks))


def write_file(ds, path: str) -> None:
    """A finished sweep to ``path``: netCDF (``.nc``, the h5netcdf engine) or CSV (``.csv``: one
    row per scene, a column per pair or oscillator value, the histories left out)."""
    if path.endswith(".nc"):
        ds.to_netcdf(path, engine="h5netcdf")
    elif path.endswith(".csv"):
        table(ds).to_csv(path, index=False)
    else:
        raise ValueError(f"output: expected a file name ending in .nc, .zarr or .csv, got {path!r}")


def table(ds):
    """One row per scene: its swept coordinates and every final value, a column per pair
    (``collision_work[1-2]``) and per oscillator (``internal_work[1]``)."""
    import pandas as pd

    lane_dims = [d for d in ds.dims if d not in ("pair", "oscillator", "time", "band_edge")]
    columns = {}
    base = ds.drop_dims([d for d in ("time",) if d in ds.dims])
    stacked = base.stack(case=lane_dims) if lane_dims else base.expand_dims("case")
    for name in lane_dims:
        columns[name] = np.asarray(stacked[name].values)
    for name in ("name", "n"):
        if name in stacked.coords and name not in columns:
            columns[name] = np.asarray(stacked[name].values)
    for name, var in stacked.data_vars.items():
        values = np.asarray(var.transpose("case", ...).values)
        if var.ndim == 1:
            columns[name] = values
        elif "pair" in var.dims:
            for k, p in enumerate(stacked["pair"].values):
                columns[f"{name}[{p}-{p + 1}]"] = values[:, k]
        elif "oscillator" in var.dims:
            for k, r in enumerate(stacked["oscillator"].values):
                columns[f"{name}[{r}]"] = values[:, k]
    return pd.DataFrame(columns)
