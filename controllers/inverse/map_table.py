"""The ``map`` searcher's thrust map: the forward model on a regular grid of the motor box,
its gradient, and its cache on disk.

Step of the data flow: thrust request -> **inverse model** (built once per forward model,
read by :class:`finsim.controllers.inverse.thrust_map.ThrustMapSearcher`; the design is in
that module's docstring).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from finsim import gait as gait_mod
from finsim.controllers.inverse.base import per_model
from finsim.controllers.inverse.loss import has_power, motor_to_positive, non_finite_error, project_z
from finsim.gait import _clip  # the clip ufunc without np.clip's wrapper (same values)

try:  # the optional compiled interpolation (controllers/inverse/_map_starts.c)
    from finsim.controllers.inverse import _map_starts
except ImportError:  # not built: numpy's
    _map_starts = None

_BUILD_BATCH = 4096  # gaits per forward call while building the map
_BLOCK_NODES = 3  # grid nodes per axis of the boxes the warm-start kernel prunes by
_MAP_FORMAT = "finsim-map-1"  # part of the disk-cache key: change it when the stored values change


def grid_axes(spacing_steps: float) -> list[np.ndarray]:
    """Normalised grid coordinates along each axis, spacing <= ``spacing_steps``."""
    lo = gait_mod.to_normalised(gait_mod.MOTOR_LOWER)[0]
    hi = gait_mod.to_normalised(gait_mod.MOTOR_UPPER)[0]
    return [np.linspace(a, b, int(np.ceil((b - a) / spacing_steps - 1e-9)) + 1)
            for a, b in zip(lo, hi)]


def _batched(fn, gaits: np.ndarray) -> np.ndarray:
    out = [np.asarray(fn(gaits[i:i + _BUILD_BATCH]), dtype=float).reshape(-1)
           for i in range(0, len(gaits), _BUILD_BATCH)]
    res = np.concatenate(out)
    if res.shape[0] != len(gaits):
        raise ValueError(f"forward model returned {res.shape[0]} values for {len(gaits)} gaits")
    return res


class ThrustMap:
    """Thrust (and power) of a forward model on a regular grid and the domain's edge.

    Attributes:
      axes: 4 arrays of normalised grid coordinates.
      grid_thrust_n: ``(n0, n1, n2, n3)`` thrust on the regular grid, N.
      grid_grad: ``(n0, n1, n2, n3, 4)`` ``dT/dz``, N per step.
      z: ``(m, 4)`` distinct projected nodes (normalised motor space, all in the
        domain), ``thrust_n`` ``(m,)`` (signed), ``power_w`` ``(m,)`` or None.
      n_gaits: distinct positive-half gaits of the map (evaluated, unless ``from_disk``:
        their thrusts came from the disk cache of :func:`thrust_map`).
    """

    def __init__(self, forward_model, spacing_steps: float = 1.0, cache_key: str | None = None):
        self.spacing_steps = float(spacing_steps)
        self.axes = grid_axes(self.spacing_steps)
        shape = tuple(len(a) for a in self.axes)
        mesh = np.meshgrid(*self.axes, indexing="ij")
        nodes = np.stack([m.ravel() for m in mesh], axis=1)  # (N, 4)
        # Only in-domain gaits are evaluated: an unattainable node takes the thrust of
        # its projection (what the saturating motors would realise).
        self.z, inverse = np.unique(np.round(project_z(nodes), 9), axis=0, return_inverse=True)
        pos, sign = motor_to_positive(gait_mod.from_normalised(self.z))
        # Each positive-half gait once; a negative-pitch node is its twin with -T.
        gaits, twin = np.unique(pos, axis=0, return_inverse=True)
        twin = twin.reshape(-1)
        cached = _load_cached(cache_key, gaits)
        self.from_disk = cached is not None
        if cached is None:
            t_pos = _batched(forward_model.mean_thrust_n, gaits)
            if not np.all(np.isfinite(t_pos)):  # a NaN map would steer every search (issue 12)
                raise non_finite_error(forward_model, "mean_thrust_n", gaits, t_pos, " of the thrust map")
            p_pos = None
            if has_power(forward_model):
                try:
                    p_pos = _batched(forward_model.mean_power_w, gaits)
                except ValueError:  # declares power but cannot give it
                    p_pos = None
            _save_cached(cache_key, gaits, t_pos, p_pos)
        else:
            t_pos, p_pos = cached
        self.thrust_n = sign * t_pos[twin]
        self.n_gaits = len(gaits)
        self.grid_thrust_n = self.thrust_n[inverse.reshape(-1)].reshape(shape)
        self.grid_grad = np.stack(np.gradient(self.grid_thrust_n, *self.axes), axis=-1)
        self.power_w = None if p_pos is None else p_pos[twin]
        self._lo = np.array([a[0] for a in self.axes])
        self._h = np.array([a[1] - a[0] for a in self.axes])
        self._n = np.array(shape)
        # (nodes, 5): thrust and gradient per node, gathered together by interpolate()
        self._values = np.concatenate([self.grid_thrust_n[..., None], self.grid_grad],
                                      axis=-1).reshape(-1, 5)
        bits = np.array([[(c >> b) & 1 for b in range(4)] for c in range(16)])  # (16, 4) cell corners
        self._corner = bits == 1  # (16, 4): corner c takes the upper node along axis a
        self._strides = np.array([int(np.prod(shape[a + 1:])) for a in range(4)])
        self._corner_offsets = bits @ self._strides  # (16,) flat offset of each corner from the cell's origin
        self._i_max = self._n - 2  # (4,) last cell origin along each axis
        self.z_sq = np.einsum("ij,ij->i", self.z, self.z)  # (m,) |z|^2, for the starts' L_k
        self._sorted = None  # sorted_by_thrust(), made on first use
        self._blocks = None  # blocks(), made on first use
        self._map_order = None  # in_map_order(), made on first use
        # what interpolate_kernel passes to the C kernel (contiguous float64 / int64)
        self._kernel_grid = (np.ascontiguousarray(self._values, dtype=np.float64),
                             np.ascontiguousarray(self._lo, dtype=np.float64),
                             np.ascontiguousarray(self._h, dtype=np.float64),
                             np.ascontiguousarray(self._i_max, dtype=np.int64),
                             np.ascontiguousarray(self._strides, dtype=np.int64),
                             np.ascontiguousarray(self._corner_offsets, dtype=np.int64),
                             np.ascontiguousarray(self._corner, dtype=np.uint8))

    def sorted_by_thrust(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(thrust (m,), z (m, 4), z_sq (m,), map index (m,)) sorted by thrust, C-contiguous.

        What the warm-start kernel reads; made once per map on first use (shared by every
        searcher on it, read-only).
        """
        if self._sorted is None:
            order = np.argsort(self.thrust_n, kind="stable")
            arrays = (*(np.ascontiguousarray(a[order], dtype=np.float64)
                        for a in (self.thrust_n, self.z, self.z_sq)),
                      np.ascontiguousarray(order, dtype=np.int64))
            for a in arrays:
                a.setflags(write=False)
            self._sorted = arrays
        return self._sorted

    def in_map_order(self) -> tuple[np.ndarray, np.ndarray]:
        """(z (m, 4), z_sq (m,)) as the warm-start kernel reads them: C-contiguous float64, read-only."""
        if self._map_order is None:
            arrays = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in (self.z, self.z_sq))
            for a in arrays:
                a.setflags(write=False)
            self._map_order = arrays
        return self._map_order

    def blocks(self) -> tuple:
        """The map's points grouped in boxes of ``_BLOCK_NODES`` grid nodes per axis, for the
        warm-start kernel's pruned visit (made once per map on first use, read-only).

        Returns ``(T (m,), z (m, 4), z_sq (m,), map index (m,), starts (b + 1,), bounds (b, 10),
        radius)``: the points in block order (ascending thrust within a block), block ``i`` at
        positions ``starts[i]:starts[i + 1]``, its bounds ``(T min, T max, z min (4), z max (4))``
        (N, steps) over its points, and ``radius`` the largest ``|z|`` of the map (steps).
        A point belongs to the block of the grid cell its (projected) coordinates fall in.
        """
        if self._blocks is None:
            cell = np.floor((self.z - self._lo) / self._h).astype(np.int64)
            cell = np.clip(cell, 0, self._n - 1) // _BLOCK_NODES
            n_blocks = (self._n - 1) // _BLOCK_NODES + 1
            block = np.ravel_multi_index(tuple(cell.T), tuple(n_blocks))
            order = np.lexsort((self.thrust_n, block))  # by block, by thrust within a block
            block = block[order]
            used, starts = np.unique(block, return_index=True)
            starts = np.append(starts, len(block)).astype(np.int64)
            t, z = self.thrust_n[order], self.z[order]
            bounds = np.column_stack([np.minimum.reduceat(t, starts[:-1]), np.maximum.reduceat(t, starts[:-1]),
                                      np.minimum.reduceat(z, starts[:-1], axis=0),
                                      np.maximum.reduceat(z, starts[:-1], axis=0)])
            arrays = (*(np.ascontiguousarray(a, dtype=np.float64) for a in (t, z, self.z_sq[order])),
                      np.ascontiguousarray(order, dtype=np.int64), np.ascontiguousarray(starts),
                      np.ascontiguousarray(bounds, dtype=np.float64))
            for a in arrays:
                a.setflags(write=False)
            self._blocks = (*arrays, float(np.sqrt(self.z_sq.max())))
        return self._blocks

    def interpolate(self, z) -> tuple[np.ndarray, np.ndarray]:
        """Multilinear interpolation at normalised points ``(k, 4)``: thrust ``(k,)``, grad ``(k, 4)``."""
        if not (type(z) is np.ndarray and z.ndim == 2 and z.dtype == np.float64):
            z = np.atleast_2d(np.asarray(z, dtype=float))
        u = (z - self._lo) / self._h
        i0 = _clip(np.floor(u).astype(int), 0, self._i_max)  # (k, 4) cell origins
        t = _clip(u - i0, 0.0, 1.0)  # (k, 4) position in the cell
        flat = (i0 @ self._strides)[:, None] + self._corner_offsets  # (k, 16) corner nodes
        tc = t[:, None, :]
        w = np.where(self._corner, tc, 1.0 - tc).prod(axis=2)  # (k, 16) corner weights
        v = np.einsum("kc,kcj->kj", w, self._values[flat])  # (k, 5)
        return v[:, 0], v[:, 1:]

    def interpolate_kernel(self, z) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`interpolate` by the compiled kernel (the same statements, bit-identical); needs it built."""
        z = np.ascontiguousarray(np.atleast_2d(z), dtype=np.float64)
        k = z.shape[0]
        thrust, grad = np.empty(k), np.empty((k, 4))
        _map_starts.interpolate(*self._kernel_grid, z, k, thrust, grad)
        return thrust, grad


def cache_dir() -> Path | None:
    """Folder of the maps cached on disk: ``$FINSIM_CACHE_DIR/maps`` or ``~/.cache/finsim/maps``.

    ``FINSIM_CACHE_DIR=""`` (empty) turns the disk cache off.
    """
    root = os.environ.get("FINSIM_CACHE_DIR")
    if root == "":
        return None
    return (Path(root) if root else Path.home() / ".cache" / "finsim") / "maps"


def _disk_key(forward_model, spacing_steps: float) -> str | None:
    """Disk-cache key of a model's map, or None for a model without ``fingerprint()``."""
    fp = getattr(forward_model, "fingerprint", None)
    if not callable(fp):
        return None
    h = hashlib.sha256(f"{_MAP_FORMAT}/{fp()}/{float(spacing_steps)!r}/power={has_power(forward_model)}".encode())
    return h.hexdigest()


def _cache_file(key: str | None) -> Path | None:
    d = cache_dir()
    return None if key is None or d is None else d / f"map-{key[:32]}.npz"


def _load_cached(key: str | None, gaits: np.ndarray):
    """(thrust (g,), power (g,) or None) of the positive gaits from the disk cache, or None."""
    path = _cache_file(key)
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path) as f:
            if f["gaits"].shape != gaits.shape or not np.array_equal(f["gaits"], gaits):
                return None
            power = f["power_w"] if f["power_w"].size else None
            return f["thrust_n"].copy(), None if power is None else power.copy()
    except (OSError, KeyError, ValueError):  # unreadable or old: rebuild
        return None


def _save_cached(key: str | None, gaits, thrust, power) -> None:
    path = _cache_file(key)
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp.npz")
        np.savez(tmp, gaits=gaits, thrust_n=thrust, power_w=np.zeros(0) if power is None else power)
        os.replace(tmp, path)  # atomic: a concurrent reader sees the old file or the new one
    except OSError:  # read-only home, full disk: the map works without the cache
        return


def thrust_map(forward_model, spacing_steps: float = 1.0) -> ThrustMap:
    """The :class:`ThrustMap` of ``forward_model``: per model object in memory, and on disk.

    In memory: built once per model object (weak reference) and spacing. On disk (see
    :func:`cache_dir`): for a model with ``fingerprint()`` (``LSTMForwardModel``: a
    sha256 of its weights, normalisation, motor table and backend), the evaluated
    thrusts are stored under a key of that fingerprint, the spacing and the file format,
    so a later process loads them (~10 ms) instead of evaluating 10 530 gaits (~1 s with
    the LSTM); the stored gaits are compared with the ones asked for before use.
    """
    return per_model(forward_model, ("thrust map", float(spacing_steps)),
                     lambda: ThrustMap(forward_model, spacing_steps, _disk_key(forward_model, spacing_steps)))
