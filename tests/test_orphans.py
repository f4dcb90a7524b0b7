"""Workers end when their driver is killed (issue 12, item 7): closed-loop grid and sweep.

Each test starts a driver in a subprocess whose workers block in a forward model (or a
sweep run function) that first writes the worker's pid to a file, kills the driver with
SIGKILL, and polls until every worker pid is gone. The poll has a generous deadline so a
loaded machine cannot fail it; nothing is timed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs /proc (Linux)")

REPO = Path(__file__).resolve().parents[1]
DEADLINE_S = 120.0  # upper bound of every wait below; the waits end as soon as the state is reached

BLOCKING = textwrap.dedent('''
    """Helpers the worker processes import: they record their pid, then block."""
    import os
    import time
    from pathlib import Path

    PID_DIR = Path(os.environ["FINSIM_TEST_PID_DIR"])


    def _record_and_block():
        (PID_DIR / f"{os.getpid()}.pid").write_text(str(os.getpid()))
        time.sleep(600)


    class BlockingModel:
        """A forward model whose first call blocks (picklable: importable by name)."""

        def mean_thrust_n(self, gaits):
            _record_and_block()

        def thrust_history_n(self, gaits):
            _record_and_block()


    def blocking_point(point):
        _record_and_block()
        return {"overall_loss": 0.0}
''')

GRID_DRIVER = textwrap.dedent('''
    from finsim.experiment.config import ClosedLoopConfig
    from finsim.experiment.grid import run_grid
    from blocking import BlockingModel
    import sys

    if __name__ == "__main__":  # spawn re-imports the main module in every worker
        cfg = ClosedLoopConfig(searchers=("gps", "mc"), weights=(1.0,), plant="point-mass",
                               n_targets=1, cycles_per_target=2)
        run_grid(cfg, sys.argv[1], workers=2, forward_model=BlockingModel(), show_progress=False)
''')

SWEEP_DRIVER = textwrap.dedent('''
    from finsim.experiment.sweep import parse_config, run_sweep
    import sys

    if __name__ == "__main__":
        cfg = parse_config({"run": {"function": "blocking:blocking_point"},
                            "grid": {"kp": [1.0, 2.0]}}, source="test")
        run_sweep(cfg, sys.argv[1], workers=2, show_progress=False)
''')


def _alive(pid: int) -> bool:
    """A process that exists and is not a zombie (an unreaped dead child counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _kill_driver_and_watch_workers(tmp_path: Path, driver_code: str, n_workers: int) -> None:
    (tmp_path / "blocking.py").write_text(BLOCKING)
    (tmp_path / "driver.py").write_text(driver_code)
    pid_dir = tmp_path / "pids"
    pid_dir.mkdir()
    env = dict(os.environ, FINSIM_TEST_PID_DIR=str(pid_dir),
               PYTHONPATH=os.pathsep.join([str(tmp_path), str(REPO), os.environ.get("PYTHONPATH", "")]))
    driver = subprocess.Popen([sys.executable, str(tmp_path / "driver.py"), str(tmp_path / "out")],
                              env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + DEADLINE_S
        while len(workers) < n_workers:
            assert driver.poll() is None, f"driver ended early: {driver.stderr.read().decode()[-2000:]}"
            assert time.monotonic() < deadline, "the workers never started"
            workers = [int(p.stem) for p in pid_dir.glob("*.pid")]
            time.sleep(0.2)
        assert all(_alive(p) for p in workers)
        driver.send_signal(signal.SIGKILL)
        driver.wait()
        deadline = time.monotonic() + DEADLINE_S
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in workers if _alive(p)], "workers outlived their killed driver"
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
        for p in workers:  # never leave a worker behind, whatever failed above
            if _alive(p):
                os.kill(p, signal.SIGKILL)


def test_closed_loop_workers_exit_when_the_driver_is_killed(tmp_path):
    _kill_driver_and_watch_workers(tmp_path, GRID_DRIVER, n_workers=2)
    # and they did not go on to write their runs' CSVs
    assert not list((tmp_path / "out").glob("closed_loop_*.csv")) or all(
        p.read_text().count("\n") <= 1 for p in (tmp_path / "out").glob("closed_loop_*.csv"))


def test_sweep_workers_exit_when_the_driver_is_killed(tmp_path):
    _kill_driver_and_watch_workers(tmp_path, SWEEP_DRIVER, n_workers=2)
