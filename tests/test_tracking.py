"""Tracking metrics (finsim.experiment.tracking) against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from finsim.experiment.tracking import tracking


def test_known_errors_give_the_known_medians_and_stalls():
    # 3 targets x 6 cycles; errors chosen by hand.
    target = np.repeat([1.0, 2.0, 3.0], 6)
    err = np.array([[0.9, 0.5, 0.4, 0.3, 0.2, 0.1],
                    [0.8, 0.6, 0.5, 0.4, 0.3, 0.2],
                    [0.7, 0.0, 0.0, 0.0, 0.0, 0.6]]).ravel()
    req = np.zeros(18)
    pred = np.zeros(18)
    req[[0, 1, 2, 3]] = [1.2, -0.6, 0.59, -0.8]   # three large requests ...
    pred[[0, 1, 2, 3]] = [0.05, -0.5, 0.0, 0.3]  # ... one stall, one of the wrong sign
    t = tracking(target, target - err, req, pred, 6)
    assert t.final_error_median_m == pytest.approx(0.2)
    assert t.final_error_p90_m == pytest.approx(np.percentile([0.1, 0.2, 0.6], 90))
    hold = [np.mean([0.5, 0.4, 0.3, 0.2, 0.1]), np.mean([0.6, 0.5, 0.4, 0.3, 0.2]), 0.12]
    assert t.hold_error_median_m == pytest.approx(np.median(hold))
    assert t.stall_fraction == pytest.approx(1 / 18)
    assert t.unanswered_fraction == pytest.approx(2 / 18)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="whole number of targets"):
        tracking(np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7), 3)
    with pytest.raises(ValueError, match="different lengths"):
        tracking(np.zeros(6), np.zeros(5), np.zeros(6), np.zeros(6), 3)


def test_latency_replay_reads_the_gait_held_at_each_cycle(tmp_path):
    import csv

    from finsim.experiment import latency

    cols = ["thrust_request_n", "stroke_amp_deg", "pitch_amp_deg", "flap_freq_hz", "offset_cycles", "w_t"]
    path = tmp_path / "run.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        w.writerow([0.5, 20, 20, 1.0, 0.0, 0.95])
        w.writerow([-0.3, 25, 15, 1.25, 0.0625, 0.95])
    req, cur, wt = latency.read_requests(path, (15.0, 15.0, 1.25, 0.0))
    np.testing.assert_array_equal(req, [0.5, -0.3])
    np.testing.assert_array_equal(cur, [[15, 15, 1.25, 0], [20, 20, 1.0, 0.0]])

    class Counting:
        calls = []

        def search(self, t, g, w_t, w_k, rng=None):
            self.calls.append((t, tuple(g), w_t, w_k))

    s = Counting()
    times = latency.replay(s, req, cur, wt, np.random.default_rng(0))
    assert times.shape == (2,) and np.all(times >= 0)
    assert s.calls[1:] == [(0.5, (15, 15, 1.25, 0), 0.95, pytest.approx(0.05)),
                           (-0.3, (20, 20, 1.0, 0.0), 0.95, pytest.approx(0.05))]
    summary = latency.summarise("x", [1.0, 2.0, 3.0])
    assert (summary.median_s, summary.max_s) == (2.0, 3.0)
