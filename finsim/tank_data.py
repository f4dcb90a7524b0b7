"""Tank data: :class:`TankData` and its files, the ``.npz`` schema and the user CSV.

Step of the data flow: **tank data** -> surrogate training (made by
:func:`finsim.tank.run_tank`, or measured).

File schema, version 1 (``.npz``, an uncompressed zip written by :func:`save` with
fixed timestamps, so the same seed gives a byte-identical file):

===================  =======================  =========  ==================================
array                shape                    dtype      meaning
===================  =======================  =========  ==================================
``schema_version``   ``()``                   int64      ``1``
``seed``             ``()``                   int64      generator seed (-1: not generated)
``gaits``            ``(n_gaits, 4)``         float64    columns ``gait_columns``
``gait_columns``     ``(4,)``                 unicode    ``finsim.gait.COLUMNS``
``stroke_deg``       ``(n_gaits, n_cycles, 50)``  float64  recorded stroke angle, deg
``pitch_deg``        ``(n_gaits, n_cycles, 50)``  float64  recorded pitch angle, deg
``thrust_n``         ``(n_gaits, n_cycles, 50)``  float64  load-cell thrust (hull +x), N
``power_w``          ``(n_gaits, n_cycles, 50)``  float64  hydrodynamic power, W
``metadata_json``    ``()``                   unicode    JSON: fin geometry, motor limits,
                                                         noise levels, filter, sampling
===================  =======================  =========  ==================================

Sample ``j`` of a cycle is at phase ``j / 50`` (phase 0: commanded stroke crossing
zero upward, ``docs/conventions.md``). ``power_w`` may be absent in user data.

User data (CSV, long layout, one row per sample, header required, any row order)::

    gait_id,cycle,sample,stroke_amp_deg,pitch_amp_deg,flap_freq_hz,offset_cycles,
    stroke_deg,pitch_deg,thrust_n[,power_w]

``gait_id`` an integer label (gaits are stored in increasing ``gait_id``), ``cycle``
``0..n_cycles-1`` (the same count for every gait), ``sample`` ``0..49``; every
``(gait_id, cycle, sample)`` exactly once; the four gait columns constant within a
``gait_id``. An example is ``tests/data/tank_example.csv``; ``docs/tank.md`` has the
details.

:func:`load` reads either format and raises :class:`TankDataError` (a
``ValueError``) naming the file, the field and what was expected.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Final

import numpy as np

from finsim import gait as gait_mod
from finsim.checks import input_file

SCHEMA_VERSION: Final = 1
SAMPLES_PER_CYCLE: Final = 50  # recorded samples per cycle (the paper's LSTM resolution)
HISTORY_FIELDS: Final = ("stroke_deg", "pitch_deg", "thrust_n", "power_w")
CSV_GAIT_COLUMNS: Final = gait_mod.COLUMNS
CSV_REQUIRED: Final = ("gait_id", "cycle", "sample") + CSV_GAIT_COLUMNS + (
    "stroke_deg", "pitch_deg", "thrust_n")
CSV_OPTIONAL: Final = ("power_w",)
# Plausibility bounds of the histories, |value| <= bound: a hundred times what the fin
# makes (~1.3 N, +-70 deg, ~2 W), so a unit slip (mN, rad*1000) or a corrupt cell
# (1e300, finite but absurd) is refused by name instead of training a NaN model.
PLAUSIBLE_ABS: Final = {"stroke_deg": 360.0, "pitch_deg": 360.0, "thrust_n": 1000.0, "power_w": 1.0e5}
_ZIP_DATE: Final = (1980, 1, 1, 0, 0, 0)

class TankDataError(ValueError):
    """A tank data file is malformed or inconsistent (message names file and field)."""


@dataclasses.dataclass(frozen=True, eq=False)
class TankData:
    """Tank time histories of a set of gaits.

    ``gaits`` is ``(n_gaits, 4)`` (columns ``finsim.gait.COLUMNS``); the histories are
    ``(n_gaits, n_cycles, 50)``; ``power_w`` is ``None`` for user data without power.
    """

    gaits: np.ndarray  # (n_gaits, 4)
    stroke_deg: np.ndarray  # (n_gaits, n_cycles, 50) deg
    pitch_deg: np.ndarray  # (n_gaits, n_cycles, 50) deg
    thrust_n: np.ndarray  # (n_gaits, n_cycles, 50) N
    power_w: np.ndarray | None  # (n_gaits, n_cycles, 50) W, or None
    seed: int = -1  # generator seed; -1 for data not made by run_tank
    metadata: dict = dataclasses.field(default_factory=dict)  # run settings (JSON-able)
    source: str = ""  # file it was read from, or "" if generated in memory

    @property
    def n_gaits(self) -> int:
        return int(self.gaits.shape[0])

    @property
    def n_cycles(self) -> int:
        return int(self.thrust_n.shape[1])

    @property
    def mean_thrust_n(self) -> np.ndarray:
        """Mean thrust of each gait over all cycles and samples, ``(n_gaits,)`` N."""
        return self.thrust_n.mean(axis=(1, 2))

    @property
    def mean_power_w(self) -> np.ndarray:
        """Mean power of each gait, ``(n_gaits,)`` W (``ValueError`` if there is none)."""
        if self.power_w is None:
            raise ValueError(f"tank data {self.source or '(in memory)'} has no power_w")
        return self.power_w.mean(axis=(1, 2))

    def sha256(self) -> str:
        """Stable hex digest of the arrays (shapes and float64 little-endian bytes).

        Metadata, seed and source do not enter: two files with the same numbers have
        the same hash. Checkpoints store it to name the data they were trained on.
        """
        h = hashlib.sha256(b"finsim-tank-v1")
        for name in ("gaits",) + HISTORY_FIELDS:
            arr = getattr(self, name)
            if arr is None:
                h.update(f"{name}:none;".encode())
                continue
            a = np.ascontiguousarray(arr, dtype="<f8")
            h.update(f"{name}:{a.shape};".encode())
            h.update(a.tobytes())
        return h.hexdigest()

# --------------------------------------------------------------------------- file I/O

def save(data: TankData, path) -> Path:
    """Write ``data`` as a schema-1 ``.npz`` (deterministic bytes), atomically.

    Returns the path written.
    """
    path = Path(path)
    meta = dict(data.metadata)
    meta["schema_version"] = SCHEMA_VERSION
    arrays = {
        "schema_version": np.array(SCHEMA_VERSION, dtype=np.int64),
        "seed": np.array(data.seed, dtype=np.int64),
        "gaits": np.asarray(data.gaits, dtype=np.float64),
        "gait_columns": np.array(gait_mod.COLUMNS),
        "metadata_json": np.array(json.dumps(meta, sort_keys=True)),
    }
    for name in HISTORY_FIELDS:
        arr = getattr(data, name)
        if arr is not None:
            arrays[name] = np.asarray(arr, dtype=np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED) as zf:
            for name, arr in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asarray(arr, order="C"), allow_pickle=False)
                info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_DATE)
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def load(path) -> TankData:
    """Read tank data from a schema-1 ``.npz`` or a user's ``.csv`` (see module docstring).

    Raises:
      FileNotFoundError: no such file.
      TankDataError: malformed or inconsistent contents (names file and field).
    """
    path = input_file(path, "tank data file", "a .npz or .csv file")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return _load_npz(path)
    if suffix == ".csv":
        return _load_csv(path)
    raise TankDataError(f"{path}: unknown tank data format {suffix!r}; expected .npz or .csv")


def _load_npz(path: Path) -> TankData:
    try:
        npz = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise TankDataError(f"{path}: not a readable .npz file ({exc})") from None
    if not isinstance(npz, np.lib.npyio.NpzFile):  # a bare .npy array under a .npz name
        raise TankDataError(f"{path}: holds a single array, not an .npz archive of the tank "
                            f"schema {SCHEMA_VERSION} (arrays {_npz_required()})")
    with npz:
        def get(name, required=True):
            if name not in npz.files:
                if required:
                    raise TankDataError(f"{path}: missing array {name!r} (schema "
                                        f"{SCHEMA_VERSION} needs {_npz_required()})")
                return None
            try:
                return npz[name]
            except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
                raise TankDataError(f"{path}: array {name!r} cannot be read ({exc})") from None

        version = get("schema_version")
        if version.shape != () or version.dtype.kind not in "iu":
            raise TankDataError(f"{path}: schema_version must be an integer scalar, got "
                                f"dtype {version.dtype} shape {version.shape}")
        if int(version) != SCHEMA_VERSION:
            raise TankDataError(f"{path}: schema_version = {int(version)}, this finsim reads "
                                f"schema_version {SCHEMA_VERSION}")
        raw_meta = get("metadata_json")
        try:
            meta = json.loads(str(raw_meta))
            if not isinstance(meta, dict):
                raise ValueError("not a JSON object")
        except ValueError as exc:
            raise TankDataError(f"{path}: metadata_json is not a JSON object ({exc})") from None
        seed = get("seed")
        if seed.shape != () or seed.dtype.kind not in "iu":
            raise TankDataError(f"{path}: seed must be an integer scalar, got dtype "
                                f"{seed.dtype} shape {seed.shape}")
        cols = get("gait_columns")
        if tuple(str(c) for c in np.atleast_1d(cols)) != gait_mod.COLUMNS:
            raise TankDataError(f"{path}: gait_columns = {list(map(str, np.atleast_1d(cols)))}, "
                                f"expected {list(gait_mod.COLUMNS)}")
        arrays = {"gaits": get("gaits")}
        for name in HISTORY_FIELDS:
            arrays[name] = get(name, required=(name != "power_w"))
    return _validated(path, arrays, seed=int(seed), metadata=meta)


def _npz_required():
    return ["schema_version", "seed", "gaits", "gait_columns", "metadata_json",
            "stroke_deg", "pitch_deg", "thrust_n"]


def _validated(path, arrays, seed, metadata) -> TankData:
    """Shape, dtype and finiteness checks shared by both readers."""
    g = arrays["gaits"]
    if g.dtype.kind not in "fiu" or g.ndim != 2 or g.shape[1] != 4 or g.shape[0] < 1:
        raise TankDataError(f"{path}: gaits has dtype {g.dtype} shape {g.shape}, expected a "
                            f"numeric (n_gaits >= 1, 4) array with columns {gait_mod.COLUMNS}")
    n = g.shape[0]
    expected = None
    out = {}
    for name in ("gaits",) + HISTORY_FIELDS:
        a = arrays[name]
        if a is None:
            out[name] = None
            continue
        if a.dtype.kind not in "fiu":
            raise TankDataError(f"{path}: {name} has dtype {a.dtype}, expected float64")
        if name != "gaits":
            if a.ndim != 3 or a.shape[0] != n or a.shape[2] != SAMPLES_PER_CYCLE or a.shape[1] < 1:
                raise TankDataError(f"{path}: {name} has shape {a.shape}, expected "
                                    f"(n_gaits={n}, n_cycles, {SAMPLES_PER_CYCLE})")
            if expected is None:
                expected = a.shape
            elif a.shape != expected:
                raise TankDataError(f"{path}: {name} has shape {a.shape}, expected {expected} "
                                    "like the other histories")
        a = np.asarray(a, dtype=np.float64)
        bad = ~np.isfinite(a)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise TankDataError(f"{path}: {name}{list(idx)} = {a[idx]}; expected finite values")
        bound = PLAUSIBLE_ABS.get(name)
        if bound is not None and a.size and np.abs(a).max() > bound:
            idx = tuple(int(i) for i in np.unravel_index(int(np.argmax(np.abs(a))), a.shape))
            raise TankDataError(f"{path}: {name}{list(idx)} = {a[idx]:g} is not plausible; "
                                f"expected |{name}| <= {bound:g} (tank_data.PLAUSIBLE_ABS)")
        out[name] = a
    try:
        gait_mod.check_gaits(out["gaits"])
    except ValueError as exc:
        raise TankDataError(f"{path}: field gaits: {exc}") from None
    return TankData(seed=seed, metadata=metadata, source=str(path), **out)


def write_csv(data: TankData, path) -> Path:
    """Write ``data`` in the user CSV layout (``gait_id`` = row index of ``gaits``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = list(CSV_REQUIRED) + (["power_w"] if data.power_w is not None else [])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(data.n_gaits):
            gv = [repr(float(v)) for v in data.gaits[i]]
            for k in range(data.n_cycles):
                for j in range(SAMPLES_PER_CYCLE):
                    row = [str(i), str(k), str(j)] + gv + [
                        repr(float(data.stroke_deg[i, k, j])), repr(float(data.pitch_deg[i, k, j])),
                        repr(float(data.thrust_n[i, k, j]))]
                    if data.power_w is not None:
                        row.append(repr(float(data.power_w[i, k, j])))
                    w.writerow(row)
    return path


def _load_csv(path: Path) -> TankData:
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:  # -sig: spreadsheet BOM
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise TankDataError(f"{path}: cannot be read as CSV text ({exc})") from None
    if not rows:
        raise TankDataError(f"{path}: empty CSV; expected a header row {','.join(CSV_REQUIRED)}")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in CSV_REQUIRED if c not in header]
    if missing:
        raise TankDataError(f"{path}: missing CSV column {missing[0]!r} (required columns: "
                            f"{', '.join(CSV_REQUIRED)}; optional: {', '.join(CSV_OPTIONAL)})")
    unknown = [c for c in header if c not in CSV_REQUIRED + CSV_OPTIONAL]
    if unknown:
        raise TankDataError(f"{path}: unknown CSV column {unknown[0]!r} (allowed: "
                            f"{', '.join(CSV_REQUIRED + CSV_OPTIONAL)})")
    if len(set(header)) != len(header):
        raise TankDataError(f"{path}: duplicate CSV column in header {header}")
    numbered = [(k, r) for k, r in enumerate(rows[1:], start=2) if any(cell.strip() for cell in r)]
    if not numbered:
        raise TankDataError(f"{path}: no data rows after the header")
    lines = [k for k, _ in numbered]  # file line of each data row (blank lines skipped)
    body = [r for _, r in numbered]
    cols = {}
    for j, name in enumerate(header):
        vals = np.empty(len(body))
        for i, r in enumerate(body):
            if len(r) != len(header):
                raise TankDataError(f"{path}: line {lines[i]} has {len(r)} fields, expected "
                                    f"{len(header)} ({','.join(header)})")
            try:
                vals[i] = float(r[j])
            except ValueError:
                raise TankDataError(f"{path}: line {lines[i]}, column {name!r}: {r[j]!r} is not "
                                    "a number") from None
        if not np.all(np.isfinite(vals)):
            i = int(np.flatnonzero(~np.isfinite(vals))[0])
            raise TankDataError(f"{path}: line {lines[i]}, column {name!r}: {body[i][j]!r}; "
                                "expected a finite number")
        cols[name] = vals
    for name in ("gait_id", "cycle", "sample"):
        v = cols[name]
        bad = (v != np.round(v)) | (v < 0) | (v > 2**31 - 1)  # huge ids would overflow int64 casts
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise TankDataError(f"{path}: line {lines[i]}, column {name!r} = {v[i]:g}; expected an "
                                f"integer in 0..{2**31 - 1}")
    gid = cols["gait_id"].astype(np.int64)
    cyc = cols["cycle"].astype(np.int64)
    smp = cols["sample"].astype(np.int64)
    if smp.max() >= SAMPLES_PER_CYCLE:
        i = int(np.argmax(smp))
        raise TankDataError(f"{path}: line {lines[i]}, column 'sample' = {smp[i]}; expected "
                            f"0..{SAMPLES_PER_CYCLE - 1} ({SAMPLES_PER_CYCLE} samples per cycle)")
    ids, ginv = np.unique(gid, return_inverse=True)
    n, nc = len(ids), int(cyc.max()) + 1
    # Before sizing arrays by nc: a mistyped huge 'cycle' would ask for gigabytes. Where
    # most of the (gait, cycle, sample) grid is missing, say so here; smaller gaps get
    # the precise message of the per-cycle checks below.
    if n * nc * SAMPLES_PER_CYCLE > 4 * len(body):
        i = int(np.argmax(cyc))
        raise TankDataError(f"{path}: {len(body)} data rows for {n} gait_id(s) with cycles "
                            f"0..{nc - 1} (largest 'cycle' = {cyc[i]} on line {lines[i]}); "
                            f"expected {n} x {nc} x {SAMPLES_PER_CYCLE} = "
                            f"{n * nc * SAMPLES_PER_CYCLE} rows, every gait with every cycle "
                            f"and sample")
    # Gait columns must be constant within a gait_id.
    gaits = np.empty((n, 4))
    for j, name in enumerate(CSV_GAIT_COLUMNS):
        v = cols[name]
        first = np.full(n, np.nan)
        order = np.arange(len(v))[::-1]
        first[ginv[order]] = v[order]  # value of the first row of each gait
        bad = v != first[ginv]
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise TankDataError(f"{path}: line {lines[i]}, column {name!r} = {v[i]:g} differs from "
                                f"{first[ginv[i]]:g} in an earlier row of gait_id {gid[i]}; "
                                "expected one gait per gait_id")
        gaits[:, j] = first
    count = np.zeros((n, nc, SAMPLES_PER_CYCLE), dtype=np.int64)
    np.add.at(count, (ginv, cyc, smp), 1)
    if np.any(count > 1):
        i, k, s = np.argwhere(count > 1)[0]
        raise TankDataError(f"{path}: gait_id {ids[i]} cycle {k} sample {s} appears "
                            f"{count[i, k, s]} times; expected once")
    if np.any(count == 0):
        i, k, s = np.argwhere(count == 0)[0]
        per = count.sum(axis=2)[i, k]
        raise TankDataError(f"{path}: gait_id {ids[i]} cycle {k} has {per} samples (sample {s} "
                            f"missing); expected {SAMPLES_PER_CYCLE} samples (0..{SAMPLES_PER_CYCLE - 1}) "
                            f"in each of {nc} cycles for every gait")
    arrays = {"gaits": gaits}
    for name in HISTORY_FIELDS:
        if name not in cols:
            arrays[name] = None
            continue
        a = np.empty((n, nc, SAMPLES_PER_CYCLE))
        a[ginv, cyc, smp] = cols[name]
        arrays[name] = a
    return _validated(path, arrays, seed=-1, metadata={"source": "csv", "gait_ids": ids.tolist()})


