"""Tests of finsim.experiment.sweep: config expansion, stable ids, local and Ray engines, resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from finsim.experiment import sweep
from finsim.surrogate import resolve_forward_model

# A cheap, deterministic run function with a known answer: loss is a paraboloid in the
# gains with its minimum at kp = 1, kd = 2, plus ki and a seed term.
FAKE_MODULE = textwrap.dedent("""
    import time

    def paraboloid(point):
        time.sleep(point.get("sleep_s", 0.0))
        loss = (point["kp"] - 1.0) ** 2 + (point["kd"] - 2.0) ** 2 + point["ki"] \\
            + 0.01 * point["seed"] + (0.1 if point["searcher"] == "mc" else 0.0)
        return {"overall_loss": loss, "thrust_loss_n": 0.5 * loss, "pid": __import__("os").getpid()}

    def fails_above_kp1(point):
        if point["kp"] > 1.0:
            raise RuntimeError("diverged at kp = %s" % point["kp"])
        return {"overall_loss": point["kp"]}
""")


@pytest.fixture
def fake_module(tmp_path, monkeypatch):
    mod_dir = tmp_path / "fakemod"
    mod_dir.mkdir()
    (mod_dir / "sweep_fake.py").write_text(FAKE_MODULE)
    monkeypatch.syspath_prepend(str(mod_dir))
    old = os.environ.get("PYTHONPATH", "")
    monkeypatch.setenv("PYTHONPATH", str(mod_dir) + (os.pathsep + old if old else ""))
    return mod_dir


def grid_config(function="sweep_fake:paraboloid", **run):
    return {
        "run": {"function": function, **run},
        "grid": {"kp": [0.5, 1.0, 2.0], "ki": [0.0, 0.1], "kd": [1.0, 2.0],
                 "searcher": ["gps"], "w_t": [0.95], "seed": [0, 1]},
    }


def strip(rows):
    """Rows without the fields that legitimately differ between runs."""
    return sorted((json.dumps({k: v for k, v in r.items() if k not in ("run_s", "pid")},
                              sort_keys=True) for r in rows))


def expected_loss(p):
    return (p["kp"] - 1) ** 2 + (p["kd"] - 2) ** 2 + p["ki"] + 0.01 * p["seed"] \
        + (0.1 if p["searcher"] == "mc" else 0.0)


# ----------------------------------------------------------------------- config
def test_grid_expands_to_the_cartesian_product():
    cfg = sweep.parse_config(grid_config())
    assert len(cfg.points) == 3 * 2 * 2 * 1 * 1 * 2
    combos = {(p["kp"], p["ki"], p["kd"], p["seed"]) for p in cfg.points}
    assert len(combos) == 24
    assert all("function" not in p for p in cfg.points)


def test_point_id_is_stable_and_order_and_int_float_independent():
    a = {"kp": 1, "ki": 0.0, "kd": 2.0, "searcher": "gps", "w_t": 1, "seed": 0, "n_targets": 3}
    b = dict(reversed(list(a.items())))
    b["kp"], b["w_t"] = 1.0, 1.0
    assert sweep.point_id(a) == sweep.point_id(b)
    assert len(sweep.point_id(a)) == 16
    c = dict(a, seed=1)
    assert sweep.point_id(c) != sweep.point_id(a)
    # the id is a pure function of the parameters: a known value guards against drift
    import hashlib
    canon = json.dumps({k: (float(v) if k in ("kp", "ki", "kd", "w_t") else v)
                        for k, v in a.items()}, sort_keys=True, separators=(",", ":"))
    assert sweep.point_id(a) == hashlib.sha256(canon.encode()).hexdigest()[:16]


def test_run_options_are_part_of_the_id():
    p1 = sweep.parse_config(grid_config(n_targets=3)).points[0]
    p2 = sweep.parse_config(grid_config(n_targets=4)).points[0]
    assert p1["n_targets"] == 3 and sweep.point_id(p1) != sweep.point_id(p2)


def test_random_search_is_seeded_and_in_range():
    cfg = {"run": {"function": "sweep_fake:paraboloid"},
           "random": {"n_samples": 50, "sampler_seed": 7, "kp": [0.1, 10.0],
                      "ki": [0.0, 0.0], "kd": [0.5, 3.0], "scale": "log",
                      "searcher": ["gps", "mc"], "seed": [0]}}
    a = sweep.parse_config(cfg).points
    b = sweep.parse_config(cfg).points
    assert a == b and len(a) == 100
    kp = np.array([p["kp"] for p in a])
    assert kp.min() >= 0.1 and kp.max() <= 10.0
    assert all(p["ki"] == 0.0 for p in a)
    # log-uniform: the median of log(kp) is near the middle of [log 0.1, log 10] = 0
    assert abs(np.median(np.log10(kp[::2]))) < 0.35
    other = sweep.parse_config({**cfg, "random": {**cfg["random"], "sampler_seed": 8}}).points
    assert other != a


@pytest.mark.parametrize("bad, match", [
    ({"grid": {"kp": [1.0], "kq": [1.0]}}, "unknown key"),
    ({"grid": {"kp": [-1.0]}}, r"kp = -1.0: must be >= 0"),
    ({"grid": {"kp": ["a"]}}, "must be a finite number"),
    ({"grid": {"w_t": [1.5]}}, r"w_t = 1.5: must be <= 1"),
    ({"grid": {"seed": [-1]}}, "seed = -1"),
    ({}, "exactly one of the tables"),
    ({"grid": {"kp": [1.0]}, "random": {"n_samples": 2}}, "exactly one of the tables"),
    ({"random": {"kp": [1.0, 2.0]}}, "missing key 'n_samples'"),
    ({"random": {"n_samples": 2, "kp": [2.0, 1.0]}}, r"\[min, max\]"),
    ({"random": {"n_samples": 2, "kp": [0.0, 1.0], "scale": "log"}}, "min > 0"),
    ({"run": {"function": "nocolon"}, "grid": {"kp": [1.0]}}, "module:function"),
    ({"run": {"kp": 1.0}, "grid": {"kp": [1.0]}}, "are swept"),
    ({"grid": {"kp": [1.0]}, "plot": {"x": "kp", "y": "kp"}}, "two axes"),
])
def test_bad_config_names_the_field(bad, match):
    with pytest.raises(ValueError, match=match):
        sweep.parse_config(bad, source="x.toml")


def test_bad_toml_names_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[grid]\nkp = [1.0,\n")
    with pytest.raises(ValueError, match="bad.toml.*not valid TOML"):
        sweep.load_config(p)
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        sweep.load_config(tmp_path / "nope.toml")


def test_example_config_parses():
    from finsim.paths import REPO_DIR

    cfg = sweep.load_config(REPO_DIR / "configs" / "sweep_example.toml")
    assert len(cfg.points) >= 4
    assert cfg.run_function == sweep.DEFAULT_RUN_FUNCTION


# ----------------------------------------------------------------------- engine
def test_local_sweep_in_process_known_answer(tmp_path, fake_module):
    cfg = sweep.parse_config(grid_config())
    rows = sweep.run_sweep(cfg, tmp_path / "out", workers=1, show_progress=False)
    assert len(rows) == 24 and all(r["status"] == "ok" for r in rows)
    for r in rows:
        assert r["overall_loss"] == pytest.approx(expected_loss(r))
    table = sweep.summarise(rows)
    best = table[0]
    assert (best["kp"], best["ki"], best["kd"]) == (1.0, 0.0, 2.0)
    assert best["n_seeds"] == 2
    assert best["overall_loss"] == pytest.approx(0.005)  # mean of 0.00 and 0.01
    # heatmap: kp x kd averaged over ki (0, 0.1) and seeds (0, 0.01): + 0.05 + 0.005
    xv, yv, grid, binned = sweep.heatmap_grid(rows, "kp", "kd")
    assert not binned and list(xv) == [0.5, 1.0, 2.0] and list(yv) == [1.0, 2.0]
    want = (xv[None, :] - 1) ** 2 + (yv[:, None] - 2) ** 2 + 0.055
    np.testing.assert_allclose(grid, want)
    text = sweep.write_summary(table, tmp_path / "out")
    assert "kp (N/m)" in text and (tmp_path / "out" / "summary.csv").exists()
    sweep.plot_heatmap(rows, "kp", "kd", tmp_path / "out" / "heatmap.png")
    assert (tmp_path / "out" / "heatmap.png").stat().st_size > 1000
    # another metric on the same axes: 10 x the loss gives 10 x the grid
    scaled = [{**r, "hold_error_m": 10 * r["overall_loss"]} for r in rows]
    _, _, grid10, _ = sweep.heatmap_grid(scaled, "kp", "kd", metric="hold_error_m")
    np.testing.assert_allclose(grid10, 10 * want)
    with pytest.raises(ValueError, match="metric 'nope'"):
        sweep.heatmap_grid(rows, "kp", "kd", metric="nope")
    # the summary ranks by the chosen metric: a hold error that favours the stiffest kp
    held = [{**r, "hold_error_m": 1.0 / r["kp"] + r["kd"]} for r in rows]
    by_hold = sweep.summarise(held, metric="hold_error_m")
    assert (by_hold[0]["kp"], by_hold[0]["kd"]) == (2.0, 1.0)
    assert by_hold[0]["hold_error_m"] == pytest.approx(1.5)
    assert [e["hold_error_m"] for e in by_hold] == sorted(e["hold_error_m"] for e in by_hold)
    assert list(by_hold[0])[6] == "hold_error_m"  # first of the metric columns
    md = sweep.write_summary(by_hold, tmp_path / "out", metric="hold_error_m")
    # a metric no run has is named with the ones they have; a bookkeeping number ranks too
    with pytest.raises(ValueError, match=r"\[plot\] metric = 'hold_eror_m': no successful run.*overall_loss"):
        sweep.summarise(held, metric="hold_eror_m")
    with pytest.raises(ValueError, match="metric = 'status'"):
        sweep.summarise(held, metric="status")
    timed = [{**r, "run_s": r["kp"]} for r in held]
    assert sweep.summarise(timed, metric="run_s")[0]["kp"] == 0.5
    header = [c.strip() for c in md.splitlines()[2].strip("|").split("|")]
    assert "settings by mean hold_error_m" in md and "hold_error_m" in header


def test_local_processes_match_in_process(tmp_path, fake_module):
    cfg = sweep.parse_config(grid_config())
    serial = sweep.run_sweep(cfg, tmp_path / "a", workers=1, show_progress=False)
    parallel = sweep.run_sweep(cfg, tmp_path / "b", workers=2, show_progress=False)
    assert strip(parallel) == strip(serial)
    assert len({r["pid"] for r in parallel}) >= 1 and os.getpid() not in {r["pid"] for r in parallel}
    on_disk = sweep.read_results(tmp_path / "b" / sweep.RESULTS_FILE)
    assert strip(on_disk) == strip(serial)


def test_failures_are_recorded_not_fatal(tmp_path, fake_module):
    cfg = sweep.parse_config(grid_config("sweep_fake:fails_above_kp1"))
    rows = sweep.run_sweep(cfg, tmp_path, workers=1, show_progress=False)
    bad = [r for r in rows if r["status"] == "error"]
    assert len(bad) == 8 and all(r["kp"] == 2.0 for r in bad)
    assert all("diverged at kp = 2.0" in r["error"] for r in bad)
    assert all(r["kp"] <= 1.0 for r in sweep.summarise(rows))


def test_unknown_run_function_is_an_error_row(tmp_path):
    cfg = sweep.parse_config(grid_config("no_such_module_xyz:f"))
    rows = sweep.run_sweep(cfg, tmp_path, workers=1, show_progress=False)
    assert {r["status"] for r in rows} == {"error"}
    assert "cannot import 'no_such_module_xyz'" in rows[0]["error"]


def test_existing_results_need_resume(tmp_path, fake_module):
    cfg = sweep.parse_config(grid_config())
    sweep.run_sweep(cfg, tmp_path, workers=1, show_progress=False)
    with pytest.raises(ValueError, match="--resume"):
        sweep.run_sweep(cfg, tmp_path, workers=1, show_progress=False)
    again = sweep.run_sweep(cfg, tmp_path, workers=1, resume=True, show_progress=False)
    assert len(again) == 24
    assert len(sweep.read_results(tmp_path / sweep.RESULTS_FILE)) == 24  # nothing re-run


def test_truncated_last_line_is_cut_and_rerun(tmp_path, fake_module):
    cfg = sweep.parse_config(grid_config())
    full = sweep.run_sweep(cfg, tmp_path / "full", workers=1, show_progress=False)
    path = tmp_path / "part" / sweep.RESULTS_FILE
    path.parent.mkdir()
    lines = (tmp_path / "full" / sweep.RESULTS_FILE).read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:5]) + lines[5][: len(lines[5]) // 2])  # a cut write
    assert len(sweep.read_results(path)) == 5
    rows = sweep.run_sweep(cfg, path.parent, workers=1, resume=True, show_progress=False)
    on_disk = sweep.read_results(path)
    assert len(on_disk) == 24 and len({r["id"] for r in on_disk}) == 24
    assert strip(on_disk) == strip(full) == strip(rows)


def test_corrupt_middle_line_names_file_and_line(tmp_path):
    path = tmp_path / sweep.RESULTS_FILE
    path.write_text('{"id": "a"}\nnot json\n{"id": "b"}\n')
    with pytest.raises(sweep.SweepFileError, match=r"results.jsonl', line 2"):
        sweep.read_results(path)
    path.write_text('{"id": "a"}\n{"x": 1}\n')
    with pytest.raises(sweep.SweepFileError, match="line 2: field 'id'"):
        sweep.read_results(path)


def test_random_search_heatmap_bins():
    # a 16 x 16 lattice cut into 4 x 4 equal bins over [min, max], 4 x 4 points each:
    # each cell is the mean of its 16 members' losses
    lattice = (np.arange(16) + 0.5) / 16
    rows = [{"status": "ok", "kp": float(a), "kd": float(b), "overall_loss": float(a + 10 * b)}
            for a in lattice for b in lattice]
    xv, yv, grid, binned = sweep.heatmap_grid(rows, "kp", "kd", n_bins=4)
    assert binned and grid.shape == (4, 4)
    edges = np.linspace(lattice[0], lattice[-1], 5)
    np.testing.assert_allclose(xv, 0.5 * (edges[:-1] + edges[1:]))
    member_mean = lattice.reshape(4, 4).mean(axis=1)
    np.testing.assert_allclose(grid, member_mean[None, :] + 10 * member_mean[:, None])


# ---------------------------------------------------------------- kill + resume
def test_killed_sweep_resumes_with_no_lost_or_duplicated_rows(tmp_path, fake_module):
    cfg_path = tmp_path / "sweep.toml"
    cfg_path.write_text(textwrap.dedent("""
        [run]
        function = "sweep_fake:paraboloid"
        sleep_s = 0.15
        [grid]
        kp = [0.5, 1.0, 2.0]
        ki = [0.0, 0.1]
        kd = [1.0, 2.0]
        seed = [0, 1]
    """))
    out = tmp_path / "out"
    results = out / sweep.RESULTS_FILE
    cmd = [sys.executable, "-m", "finsim.cli", "sweep", str(cfg_path), "--out", str(out),
           "--workers", "2"]
    env = dict(os.environ, FINSIM_NO_PROGRESS="1")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        k = 0
        while proc.poll() is None:
            k = results.read_text().count("\n") if results.exists() else 0
            if k >= 4:
                os.killpg(proc.pid, signal.SIGKILL)  # the runner and its workers
                break
            try:
                proc.wait(timeout=0.02)
            except subprocess.TimeoutExpired:
                pass
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    partial = sweep.read_results(results)
    assert 4 <= len(partial) < 24

    done = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    resumed = sweep.read_results(results)
    ids = [r["id"] for r in resumed]
    assert len(ids) == 24 and len(set(ids)) == 24  # none lost, none duplicated
    assert strip(resumed[: len(partial)]) == strip(partial)  # earlier rows untouched

    cfg = sweep.load_config(cfg_path)
    uninterrupted = sweep.run_sweep(cfg, tmp_path / "ref", workers=1, show_progress=False)
    assert strip(resumed) == strip(uninterrupted)
    assert (out / sweep.HEATMAP_PNG).exists() and (out / sweep.SUMMARY_MD).exists()
    assert "| 1 | 0 | 2 |" in (out / sweep.SUMMARY_MD).read_text().splitlines()[4]


# ------------------------------------------------------------------------- Ray
@pytest.mark.ray
def test_sweep_on_a_local_ray(tmp_path, fake_module):
    pytest.importorskip("ray", reason="ray is not installed (extra 'ray')")
    cfg = sweep.parse_config(grid_config())
    ref = sweep.run_sweep(cfg, tmp_path / "ref", workers=1, show_progress=False)
    rows = sweep.run_sweep(cfg, tmp_path / "ray", workers=1, ray_address="local",
                           show_progress=False)
    assert strip(rows) == strip(ref)
    assert os.getpid() not in {r["pid"] for r in rows}  # ran in Ray workers
    import ray

    assert not ray.is_initialized()  # the sweep stopped the Ray it started


def test_missing_ray_gives_a_clear_message(tmp_path, monkeypatch, fake_module, capsys):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *a, **kw):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    monkeypatch.delitem(sys.modules, "ray", raising=False)
    cfg_path = tmp_path / "s.toml"
    cfg_path.write_text('[run]\nfunction = "sweep_fake:paraboloid"\n[grid]\nkp = [1.0]\n')
    from finsim import cli

    code = cli.main(["sweep", str(cfg_path), "--out", str(tmp_path / "o"),
                     "--ray-address", "auto"])
    assert code == 3
    assert "pip install 'finsim[ray]'" in capsys.readouterr().err


# ------------------------------------------------------- one real closed-loop point
def test_real_tiny_closed_loop_point(tmp_path):
    """The default run function on a tiny point-mass run with the analytic forward model."""
    cfg = sweep.parse_config({
        "run": {"n_targets": 1, "cycles_per_target": 3, "plant": "point-mass",
                "forward_model": "analytic"},
        "grid": {"kp": [2.0], "kd": [4.0], "searcher": ["gps"], "w_t": [0.9], "seed": [3]},
    })
    rows = sweep.run_sweep(cfg, tmp_path / "a", workers=1, show_progress=False)
    assert len(rows) == 1 and rows[0]["status"] == "ok", rows[0].get("error")
    r = rows[0]
    # overall loss is the mean of w_t L_t + w_k L_k, so the mean losses combine linearly
    assert r["overall_loss"] == pytest.approx(0.9 * r["thrust_loss_n"] + 0.1 * r["kinematic_loss"])
    assert r["physics_steps"] > 0 and r["sim_time_s"] > 0
    # same point, same seed: the same losses (timings aside)
    again = sweep.run_sweep(cfg, tmp_path / "b", workers=1, show_progress=False)[0]
    for k in ("overall_loss", "thrust_loss_n", "kinematic_loss", "hold_error_m", "physics_steps"):
        assert again[k] == r[k]


def test_bad_forward_model_name():
    with pytest.raises(ValueError, match="forward_model = 'lstmm'"):
        resolve_forward_model("lstmm", "[run] forward_model")


def test_a_cut_off_first_line_is_not_appended_to_without_resume(tmp_path, fake_module):
    # A sweep killed during its first write leaves a fragment and no complete row.
    out = tmp_path / "sweep"
    out.mkdir()
    (out / sweep.RESULTS_FILE).write_bytes(b'{"id": "abc", "sta')
    with pytest.raises(ValueError, match="--resume"):
        sweep.run_sweep(sweep.parse_config(grid_config()), out, workers=1, show_progress=False)
    assert (out / sweep.RESULTS_FILE).read_bytes() == b'{"id": "abc", "sta'
    rows = sweep.run_sweep(sweep.parse_config(grid_config()), out, workers=1, resume=True, show_progress=False)
    on_disk = sweep.read_results(out / sweep.RESULTS_FILE)
    assert len(rows) == 24 and strip(on_disk) == strip(rows)
