"""Property-based tests (hypothesis) over the loaders, the config parsers and the searcher API.

The contract (docs/reliability.md): a random bad input gets a named error of the
documented type (``ValueError`` or a subclass of it, ``FileNotFoundError`` for a
missing file), never a traceback of another type and never a silent result. A value
that passes is checked to be what was asked for.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from finsim.controllers.inverse import ForwardModelError, make_searcher  # noqa: E402
from finsim.controllers.inverse.analytic import AnalyticThrustModel  # noqa: E402
from finsim import tank_data  # noqa: E402

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# Anything a TOML file or a Python caller could put in a value.
scalars = st.one_of(st.none(), st.booleans(), st.integers(min_value=-2**70, max_value=2**70),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=6)


def _named(exc: BaseException) -> bool:
    """A message that names something: not empty, not only a Python conversion error."""
    text = str(exc)
    return bool(text) and not text.startswith(("could not convert", "cannot convert", "Overflow"))


# --- loaders -------------------------------------------------------------------------
CSV_HEADER = ("gait_id,cycle,sample,stroke_amp_deg,pitch_amp_deg,flap_freq_hz,offset_cycles,"
              "stroke_deg,pitch_deg,thrust_n")


@SETTINGS
@given(row=st.integers(min_value=0, max_value=49), column=st.integers(min_value=0, max_value=9),
       cell=st.one_of(st.text(max_size=6), st.floats().map(repr), st.integers().map(str)))
def test_tank_csv_with_one_random_cell_loads_or_names_the_cell(tmp_path_factory, row, column, cell):
    rows = []
    for s in range(50):
        rows.append(["0", "0", str(s), "40.0", "32.0", "1.25", "0.0625", "1.0", "2.0", "0.1"])
    rows[row][column] = cell.replace(",", ";").replace("\n", " ")
    path = tmp_path_factory.mktemp("csv") / "t.csv"
    path.write_text(CSV_HEADER + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    try:
        data = tank_data.load(path)
    except tank_data.TankDataError as exc:
        assert _named(exc) and str(path) in str(exc)
    else:
        for name in ("stroke_deg", "pitch_deg", "thrust_n"):
            a = getattr(data, name)
            assert np.all(np.isfinite(a)) and np.abs(a).max() <= tank_data.PLAUSIBLE_ABS[name]


@SETTINGS
@given(d=st.dictionaries(st.sampled_from(["input_mean", "input_std", "target_mean", "target_std"]),
                         values, max_size=4))
def test_checkpoint_statistics_load_or_raise_value_error(d):
    from finsim.surrogate.data import ZScore

    try:
        z = ZScore.from_dict(d, 4)
    except ValueError as exc:
        assert _named(exc)
    else:
        assert np.all(np.isfinite(z.input_mean)) and np.all(z.input_std > 0)
        assert math.isfinite(z.target_mean) and math.isfinite(z.target_std) and z.target_std > 0


# --- config parsers --------------------------------------------------------------------------
CLOSED_LOOP_KEYS = ["seed", "n_targets", "cycles_per_target", "plant", "searchers", "weights",
                    "kalman_uses_thrust", "position_noise_m", "sensor_period_s", "target_mode", "pid",
                    "initial_gait", "closed_loop", "nonsense"]


@SETTINGS
@given(table=st.dictionaries(st.sampled_from(CLOSED_LOOP_KEYS), values, max_size=4))
def test_closed_loop_config_builds_or_raises_value_error(table):
    from finsim.experiment.config import MAX_TARGETS, ClosedLoopConfig, config_from_dict

    try:
        cfg = config_from_dict(table, source="prop.toml")
    except ValueError as exc:
        assert _named(exc)
    else:
        assert isinstance(cfg, ClosedLoopConfig)
        assert isinstance(cfg.kalman_uses_thrust, (bool, np.bool_))
        assert 1 <= cfg.n_targets <= MAX_TARGETS
        assert not isinstance(cfg.seed, bool) and cfg.seed >= 0


SWEEP_RUN_KEYS = ["forward_model", "n_targets", "plant", "pid", "bogus", "function"]


@SETTINGS
@given(run=st.dictionaries(st.sampled_from(SWEEP_RUN_KEYS), values, max_size=3),
       grid=st.dictionaries(st.sampled_from(["kp", "ki", "kd", "searcher", "w_t", "seed", "extra"]),
                            values, max_size=3))
def test_sweep_config_parses_or_raises_value_error_at_parse_time(run, grid):
    from finsim.experiment.sweep import DEFAULT_RUN_FUNCTION, parse_config
    from finsim.experiment.sweep.engines import point_config

    try:
        cfg = parse_config({"run": run, "grid": grid}, source="prop.toml")
    except ValueError as exc:
        assert _named(exc)
    else:
        assert cfg.points
        if cfg.run_function == DEFAULT_RUN_FUNCTION:  # parse time already proved every point runs
            for p in cfg.points:
                point_config(p)


@SETTINGS
@given(table=st.dictionaries(st.sampled_from(["seed", "out", "plot", "no_progress", "bad"]), values,
                             max_size=3))
def test_cli_config_file_resolves_or_raises_value_error(tmp_path_factory, table):
    import argparse

    import finsim.cli.tank as tank_cli

    path = tmp_path_factory.mktemp("cfg") / "c.toml"
    lines = []
    for k, v in table.items():  # TOML by hand: every scalar kind TOML has
        if isinstance(v, bool):
            lines.append(f"{k} = {'true' if v else 'false'}")
        elif isinstance(v, int):
            lines.append(f"{k} = {v if abs(v) < 2**63 else 1}")
        elif isinstance(v, float):
            lines.append(f"{k} = {'nan' if math.isnan(v) else ('inf' if v > 0 else '-inf') if math.isinf(v) else repr(v)}")
        elif isinstance(v, str):
            lines.append(f"{k} = {json.dumps(v)}")
        else:
            lines.append(f"{k} = [1, 2]")
    path.write_text("\n".join(lines) + "\n")
    try:
        opts = tank_cli.options(argparse.Namespace(config=path))
    except ValueError as exc:
        assert _named(exc)
    else:
        assert isinstance(opts.seed, int) and not isinstance(opts.seed, bool) and opts.seed >= 0
        assert isinstance(opts.no_progress, bool)


# --- the searcher API ------------------------------------------------------------------------
thrusts = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.booleans(), st.text(max_size=4),
                    st.integers(min_value=-10, max_value=10), st.none())


@SETTINGS
@given(name=st.sampled_from(["mc", "hjps", "gps", "map", "nelder-mead", "powell"]), target=thrusts,
       gait=st.lists(st.floats(min_value=-100, max_value=100), min_size=1, max_size=5),
       w_t=st.one_of(st.floats(min_value=-1, max_value=2), st.booleans()))
def test_search_returns_a_finite_answer_or_raises_value_error(name, target, gait, w_t):
    s = make_searcher(name, AnalyticThrustModel())
    try:
        r = s.search(target, gait, w_t, 0.1, rng=np.random.default_rng(0))
    except ValueError as exc:
        assert _named(exc)
    else:
        assert math.isfinite(r.loss) and np.all(np.isfinite(r.gait))
        assert not isinstance(target, (bool, str)) and abs(float(target)) <= 5.0


class _RandomNaN(AnalyticThrustModel):
    """The toy model with NaN at a random subset of gaits (seeded per call)."""

    def __init__(self, p_nan: float, seed: int):
        super().__init__()
        self.p_nan, self.rng = p_nan, np.random.default_rng(seed)

    def mean_thrust_n(self, gaits):
        t = np.array(super().mean_thrust_n(gaits), dtype=float)
        t[self.rng.random(len(t)) < self.p_nan] = np.nan
        return t


@SETTINGS
@given(name=st.sampled_from(["mc", "hjps", "gps", "map", "nelder-mead", "powell"]),
       p_nan=st.floats(min_value=0.0, max_value=1.0), seed=st.integers(0, 1000),
       target=st.floats(min_value=-1.2, max_value=1.2))
def test_a_partly_nan_model_gives_forward_model_error_or_a_finite_answer(name, p_nan, seed, target):
    try:
        r = make_searcher(name, _RandomNaN(p_nan, seed)).search(
            target, (20.0, 15.0, 1.25, 0.0), 0.9, 0.1, rng=np.random.default_rng(seed))
    except ForwardModelError as exc:
        assert "_RandomNaN.mean_thrust_n" in str(exc)
    else:
        assert math.isfinite(r.loss) and math.isfinite(r.thrust_n)
