"""Virtual test tank: the paper's experiment on the blade-element fin model.

Step of the data flow: gait -> motor histories -> hydrodynamics -> **tank data** ->
surrogate training.

The paper's NRL tank data is not public; :func:`run_tank` makes a stand-in from
physics. For each gait (default: all 864 of :func:`finsim.gait.experimental_grid`):

1. motor histories (:mod:`finsim.motor`) over ``1 + n_cycles`` steady cycles at
   ``fine_samples_per_cycle`` (200) samples per cycle; the first cycle only settles
   the load-cell filter and is dropped;
2. blade-element thrust and power of the fin pair from the *true* histories
   (:func:`finsim.hydro.thrust_from_histories`), each cycle ``k`` scaled by a gain
   ``1 + g_k``, ``g_k ~ N(0, cycle_gain_std)`` (default 2 %): the cycle-to-cycle
   variation of a real tank (wake and flow unsteadiness), which the quasi-steady
   model lacks;
3. a load-cell model: first-order low-pass with cutoff ``load_cell_cutoff_hz``
   (15 Hz, time constant 10.6 ms; exact zero-order-hold discretisation), then resampled
   to 50 points per cycle (phases ``j / 50``) and white noise of
   ``load_cell_noise_n`` (0.01 N) added;
4. the recorded stroke and pitch angles: the true histories at the 50 phases plus
   white noise of ``angle_noise_deg`` (0.3 deg, encoder and sampling error);
5. power: the hydrodynamic power of step 2 (with the cycle gain, no sensor noise; a
   computed quantity, not a measurement), each of the 50 samples the trapezoid average
   over its 1/50-cycle bin of the fine samples. Single instantaneous samples would
   alias: the reversible added-mass power follows the servo's short acceleration
   spikes, and at 50 samples per cycle its sampled mean is not zero (up to -0.5 W);
   the bin average makes the recorded mean power the mean of the fine history.

Randomness comes only from ``np.random.default_rng(seed)``, drawn once for the whole
run in a fixed order (cycle gains, stroke noise, pitch noise, thrust noise), so the
chunking used for speed does not change the result.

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
import math
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Final

import numpy as np

from finsim import gait as gait_mod
from finsim import hydro
from finsim import motor as motor_mod
from finsim import paths

SCHEMA_VERSION: Final = 1
SAMPLES_PER_CYCLE: Final = 50  # recorded samples per cycle (the paper's LSTM resolution)
HISTORY_FIELDS: Final = ("stroke_deg", "pitch_deg", "thrust_n", "power_w")
CSV_GAIT_COLUMNS: Final = gait_mod.COLUMNS
CSV_REQUIRED: Final = ("gait_id", "cycle", "sample") + CSV_GAIT_COLUMNS + (
    "stroke_deg", "pitch_deg", "thrust_n")
CSV_OPTIONAL: Final = ("power_w",)
_ZIP_DATE: Final = (1980, 1, 1, 0, 0, 0)
_CHUNK_GAITS: Final = 48


class TankDataError(ValueError):
    """A tank data file is malformed or inconsistent (message names file and field)."""


@dataclasses.dataclass(frozen=True)
class TankConfig:
    """Settings of the virtual tank run (all recorded in the file's metadata)."""

    n_cycles: int = 5  # recorded cycles per gait (the paper: 5)
    fine_samples_per_cycle: int = 200  # samples per cycle of the true histories
    angle_noise_deg: float = 0.3  # std of the recorded stroke/pitch noise, deg
    load_cell_cutoff_hz: float = 15.0  # first-order low-pass cutoff of the load cell, Hz
    load_cell_noise_n: float = 0.01  # std of the load-cell noise, N
    cycle_gain_std: float = 0.02  # std of the per-cycle force gain (cycle-to-cycle variation)
    fin: hydro.FinGeometry = hydro.DEFAULT_FIN  # fin geometry (one fin of the pair)
    motor: motor_mod.MotorModel = motor_mod.DEFAULT_MOTOR  # motor model of both fins

    def __post_init__(self):
        for name in ("n_cycles", "fine_samples_per_cycle"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"TankConfig.{name} = {v!r}: must be an integer >= 1")
        if self.fine_samples_per_cycle % SAMPLES_PER_CYCLE:
            raise ValueError(f"TankConfig.fine_samples_per_cycle = {self.fine_samples_per_cycle}: "
                             f"must be a multiple of {SAMPLES_PER_CYCLE}")
        for name in ("angle_noise_deg", "load_cell_noise_n", "cycle_gain_std"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"TankConfig.{name} = {v!r}: must be a finite number >= 0")
        v = self.load_cell_cutoff_hz
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"TankConfig.load_cell_cutoff_hz = {v!r}: must be a finite number > 0")

    def metadata(self) -> dict:
        return {
            "n_cycles": self.n_cycles,
            "samples_per_cycle": SAMPLES_PER_CYCLE,
            "fine_samples_per_cycle": self.fine_samples_per_cycle,
            "angle_noise_deg": self.angle_noise_deg,
            "load_cell_cutoff_hz": self.load_cell_cutoff_hz,
            "load_cell_noise_n": self.load_cell_noise_n,
            "cycle_gain_std": self.cycle_gain_std,
            "fin": dataclasses.asdict(self.fin),
            "motor": {"stroke": dataclasses.asdict(self.motor.stroke),
                      "pitch": dataclasses.asdict(self.motor.pitch)},
        }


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

# --------------------------------------------------------------------------- generation

def run_tank(gaits=None, seed: int = 0, config: TankConfig = TankConfig(),
             progress: bool = False) -> TankData:
    """Run the virtual tank (see the module docstring for the steps).

    Args:
      gaits: ``(n, 4)`` gaits; default all 864 experimental grid gaits.
      seed: seed of ``np.random.default_rng``.
      config: tank settings.
      progress: show a tqdm progress bar over chunks of gaits.

    Returns:
      :class:`TankData` with histories ``(n, config.n_cycles, 50)``.
    """
    g = gait_mod.experimental_grid() if gaits is None else gait_mod.check_gaits(gaits)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0")
    n, nc, m = len(g), config.n_cycles, SAMPLES_PER_CYCLE
    fine = config.fine_samples_per_cycle
    rng = np.random.default_rng(int(seed))
    gains = 1.0 + config.cycle_gain_std * rng.standard_normal((n, nc))
    stroke_noise = config.angle_noise_deg * rng.standard_normal((n, nc, m))
    pitch_noise = config.angle_noise_deg * rng.standard_normal((n, nc, m))
    thrust_noise = config.load_cell_noise_n * rng.standard_normal((n, nc, m))

    out = {k: np.empty((n, nc, m)) for k in HISTORY_FIELDS}
    tau_s = 1.0 / (2.0 * np.pi * config.load_cell_cutoff_hz)
    starts = range(0, n, _CHUNK_GAITS)
    if progress:
        from tqdm import tqdm
        starts = tqdm(starts, desc="tank", unit="chunk", total=-(-n // _CHUNK_GAITS))
    step = fine // m
    for i0 in starts:
        sl = slice(i0, min(n, i0 + _CHUNK_GAITS))
        gc = g[sl]
        h = config.motor.histories(gc, samples_per_cycle=fine, n_cycles=nc + 1, start_cycle=-1.0)
        thrust, power = hydro.thrust_from_histories(h, config.fin)  # (k, (nc+1) fine)
        gain = np.concatenate([np.ones((len(gc), 1)), gains[sl]], axis=1)  # warm-up gain 1
        gain = np.repeat(gain, fine, axis=1)
        thrust = thrust * gain
        power = power * gain
        dt_s = 1.0 / (gc[:, 2] * fine)  # (k,) s
        filtered = _low_pass(thrust, dt_s, tau_s)
        rec = slice(fine, None, step)  # drop the warm-up cycle, keep phases j / 50
        shape = (len(gc), nc, m)
        out["thrust_n"][sl] = filtered[:, rec].reshape(shape) + thrust_noise[sl]
        out["power_w"][sl] = _bin_average(power, fine, step).reshape(shape)
        out["stroke_deg"][sl] = h.stroke_deg[:, rec].reshape(shape) + stroke_noise[sl]
        out["pitch_deg"][sl] = h.pitch_deg[:, rec].reshape(shape) + pitch_noise[sl]
    return TankData(gaits=g.copy(), seed=int(seed), metadata=config.metadata(), **out)


def _bin_average(x, fine, step):
    """Trapezoid average of ``x`` over the bin of width ``step`` centred on each kept sample.

    ``x`` is ``(k, (1 + n_cycles) * fine)`` with the warm-up cycle first; the result is
    ``(k, n_cycles * fine // step)`` at the samples ``fine, fine + step, ...``. The
    weights (1/2, 1, ..., 1, 1/2) / step sum to one and every fine sample of the record
    gets total weight 1/step, so the mean over cycles equals the mean of ``x``
    (periodic steady state).
    """
    n_keep = (x.shape[1] - fine) // step
    half = step // 2
    idx = fine + step * np.arange(n_keep)[:, None] + np.arange(-half, half + 1)[None, :]
    w = np.ones(2 * half + 1)
    w[[0, -1]] = 0.5
    w /= w.sum()
    idx = np.where(idx >= x.shape[1], idx - x.shape[1] + fine, idx)  # wrap (periodic)
    return np.einsum("kjw,w->kj", x[:, idx], w)


def _low_pass(x, dt_s, tau_s):
    """First-order low-pass ``tau y' = x - y`` (zero-order hold), rows ``(k, n_steps)``.

    Starts at ``y = x[:, 0]``; ``dt_s`` is ``(k,)``.
    """
    a = -np.expm1(-dt_s / tau_s)  # (k,) exact ZOH gain
    y = np.empty_like(x)
    yk = x[:, 0].copy()
    for j in range(x.shape[1]):
        yk += a * (x[:, j] - yk)
        y[:, j] = yk
    return y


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
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"tank data file {path} does not exist")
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
        if np.any(v != np.round(v)) or np.any(v < 0):
            i = int(np.flatnonzero((v != np.round(v)) | (v < 0))[0])
            raise TankDataError(f"{path}: line {lines[i]}, column {name!r} = {v[i]:g}; expected an "
                                "integer >= 0")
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


# --------------------------------------------------------------------------- defaults

def default_path(seed: int = 0) -> Path:
    """``finsim.paths.cache_dir() / f"tank_v1_seed{seed}.npz"``."""
    return paths.cache_dir() / f"tank_v{SCHEMA_VERSION}_seed{seed}.npz"


def default_data(seed: int = 0, progress: bool = False) -> TankData:
    """The default tank data set (864 gaits, default settings), generated if missing.

    Raises:
      TankDataError: the cached file exists but is not valid, or was made with another
        seed (the message says to delete it to regenerate).
    """
    path = default_path(seed)
    if not path.exists():
        save(run_tank(seed=seed, progress=progress), path)
    data = load(path)
    if data.seed != seed or data.n_gaits != len(gait_mod.experimental_grid()):
        raise TankDataError(f"{path}: holds seed {data.seed} with {data.n_gaits} gaits, expected "
                            f"seed {seed} with 864; delete the file to regenerate it")
    return data


# --------------------------------------------------------------------------- figure

def plot_mean_thrust(data: TankData, path) -> Path:
    """Heatmaps of mean thrust vs stroke and pitch amplitude, one panel per frequency.

    Each cell shows the best offset's mean thrust (the maximum over the four offsets);
    unattainable gaits (outside the paper's lines) are hatched. Needs the full grid.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = data.gaits
    s_vals, p_vals = np.array(gait_mod.STROKE_AMPS_DEG), np.array(gait_mod.PITCH_AMPS_DEG)
    f_vals = np.array(gait_mod.FLAP_FREQS_HZ)
    mt = data.mean_thrust_n
    grid = np.full((len(f_vals), len(p_vals), len(s_vals)), np.nan)
    for i, row in enumerate(g):
        a = np.flatnonzero(np.isclose(s_vals, row[0]))
        b = np.flatnonzero(np.isclose(p_vals, row[1]))
        c = np.flatnonzero(np.isclose(f_vals, row[2]))
        if len(a) and len(b) and len(c):
            grid[c[0], b[0], a[0]] = np.nanmax([grid[c[0], b[0], a[0]], mt[i]])
    vmax = float(np.nanmax(np.abs(grid)))
    fig, axes = plt.subplots(2, 3, figsize=(11, 7), constrained_layout=True)
    for k, ax in enumerate(axes.ravel()):
        im = ax.imshow(grid[k], origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax)
        ax.set_xticks(range(len(s_vals)), [f"{v:g}" for v in s_vals])
        ax.set_yticks(range(len(p_vals)), [f"{v:g}" for v in p_vals])
        ax.set_title(f"ff = {f_vals[k]:g} Hz")
        ax.set_xlabel("stroke amplitude (deg)")
        ax.set_ylabel("pitch amplitude (deg)")
        for b, pv in enumerate(p_vals):
            for a, sv in enumerate(s_vals):
                ok = gait_mod.is_attainable([sv, pv, f_vals[k], 0.0])[0]
                ax.text(a, b, f"{grid[k, b, a]:.2f}", ha="center", va="center", fontsize=7,
                        color="k" if ok else "0.45")
                if not ok:
                    ax.add_patch(plt.Rectangle((a - 0.5, b - 0.5), 1, 1, fill=False,
                                               hatch="///", edgecolor="0.5", linewidth=0))
    fig.colorbar(im, ax=axes, shrink=0.8, label="mean thrust, best offset (N)")
    fig.suptitle("Virtual tank: mean thrust of the fin pair (hatched: unattainable)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
