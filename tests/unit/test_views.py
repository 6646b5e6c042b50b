"""The recorder's views: EdgeTracker's window against the plain definition (every tick older than
k - TELEMETRY_WINDOW_TICKS forgotten when tick k arrives, in or out of order), and the Rerun
view's buffered poses (every kept pose reaches the .rrd as one transform and one trail point)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st

from cpf.wire import Telemetry
from ground_station import foxglove_out as fx
from ground_station.rerun_out import RerunLog

W = fx.TELEMETRY_WINDOW_TICKS


class PlainTracker:
    """The definition: a dict per vehicle, swept whole at every message."""

    def __init__(self, edges):
        self.edges, self.ticks = edges, {}

    def on_telemetry(self, m):
        vid, k = m.vehicle, m.k
        mine = self.ticks.setdefault(vid, {})
        mine[k] = (m.t_s, m.gamma, frozenset(m.heard))
        for old in [kk for kk in mine if kk < k - W]:
            del mine[old]
        out = []
        for i, j in self.edges:
            if vid not in (i, j):
                continue
            other = self.ticks.get(j if vid == i else i, {}).get(k)
            if other is None:
                continue
            (t_i, g_i, h_i), (_, g_j, h_j) = (mine[k], other) if vid == i else (other, mine[k])
            out.append(fx.EdgeSample((i, j), k, t_i, j in h_i and i in h_j, g_i - g_j))
        return out


def _telemetry(vid: int, k: int) -> Telemetry:
    return Telemetry(vehicle=vid, k=k, t_s=0.1 * k, gamma=float(k + vid), gamma_dot=0.5, z=0.0,
                     p_ned_m=[0.0, 0.0, 0.0], e_norm_m=0.0,
                     heard=[j for j in (1, 2, 3) if j != vid and (k + j) % 3])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([1, 2, 3]), st.integers(0, 3 * W)), max_size=400))
def test_edge_tracker_equals_the_plain_window(messages):
    edges = ((1, 2), (2, 3))
    fast, plain = fx.EdgeTracker(edges), PlainTracker(edges)
    for vid, k in messages:
        assert fast.on_telemetry(_telemetry(vid, k)) == plain.on_telemetry(_telemetry(vid, k))
    for vid, ticks in plain.ticks.items():
        assert dict(sorted(fast._ticks[vid].items())) == dict(sorted(ticks.items()))


def test_edge_tracker_in_order_keeps_one_window():
    tracker = fx.EdgeTracker(((1, 2),))
    for k in range(5 * W):
        tracker.on_telemetry(_telemetry(1, k))
        tracker.on_telemetry(_telemetry(2, k))
    assert sorted(tracker._ticks[1]) == list(range(4 * W - 1, 5 * W))


def test_buffered_poses_reach_the_rrd(tmp_path):
    """States at 10 Hz for 20 s, poses kept at 2 Hz: 40 transforms and 40 trail points in the
    file, at the kept states' mission times, and the file verifies."""
    rrd = tmp_path / "poses.rrd"
    log = RerunLog(None, rrd_path=rrd, pose_hz=2.0)
    for k in range(200):
        x = [0.5 * k, 1.0, 2.0, 1.0, 0.0, 0.0, 0.0] + [0.0] * 6
        log.on_message("state", 1, {"vehicle": 1, "k": k, "t_s": 0.1 * k, "x": x,
                                    "u_applied": [0.0, 0.0, 0.0]})
    log.close()
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert rerun is not None
    verify = subprocess.run([rerun, "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    summary = subprocess.run([rerun, "rrd", "print", str(rrd)], capture_output=True, text=True).stdout
    rows = {entity: sum(int(line.split(" with ")[1].split()[0]) for line in summary.splitlines()
                        if line.startswith("Chunk(") and f"{entity} " in line)
            for entity in ("/world/vehicles/1", "/world/trails/1")}
    assert rows == {"/world/vehicles/1": 40, "/world/trails/1": 40}
    table = subprocess.run([rerun, "rrd", "print", "-vvv", str(rrd)], capture_output=True, text=True).stdout
    points = re.findall(r"\[\[([-0-9.]+), 1\.0, 2\.0\]\]", table)     # trail positions and translations
    assert sorted(float(x) for x in points) == sorted(2 * [2.5 * n for n in range(40)])   # k = 5 n
