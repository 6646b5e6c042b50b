"""The views of a lockstep launch cover the whole mission (issue 25 item 4): the recorder defers
the views while it is behind and derives them once it has caught up, instead of shedding them."""

from __future__ import annotations

from mcap.reader import make_reader

from cpf import keys
from ground_station.foxglove_out import pose_topic

from .conftest import write_scenario

DURATION_S = 200


def _pose_log_times(path, fleet: str, ids) -> dict[int, list[int]]:
    topics = {pose_topic(fleet, vid): vid for vid in ids}
    out: dict[int, list[int]] = {vid: [] for vid in ids}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(topics)):
            out[topics[channel.topic]].append(message.log_time)
    return out


def test_a_lockstep_launch_has_pose_views_without_gaps(tmp_path, launch):
    sc = write_scenario(tmp_path, "paper", "views", duration_s=DURATION_S)
    run_ = launch(sc, "views")
    code = run_.wait(900)
    assert code in (0, 4), run_.log()[-3000:]
    fleet = keys.fleet_name("views")
    times = _pose_log_times(run_.out / "run.mcap", fleet, (1, 2, 3))
    from ground_station.recording import read_recording

    rec = read_recording(run_.out / "run.mcap")
    epoch = min(t[0] for t in rec.log_time_ns.values() if t)
    for vid, t in times.items():
        assert t, f"vehicle {vid}: no pose view"
        t = sorted(t)
        gaps = [(b - a) / 1e9 for a, b in zip(t, t[1:])]
        assert max(gaps) <= 1.0, (vid, max(gaps), len(t))
        assert (t[0] - epoch) / 1e9 <= 1.0 and (t[-1] - epoch) / 1e9 >= DURATION_S - 1.0, vid
    views = run_.run_section()["views"]
    assert not any(k.startswith("dropped_") for k in views), views
