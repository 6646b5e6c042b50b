"""Link traces: the CSV format, replay in the relay and in a mission, and bad input."""

from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

import mission.simulate as simulate
from cpf import keys
from cpf.bus import InMemoryBus
from cli import app
from cpf.errors import ConfigError, ScenarioError
from cpf.linktrace import read_trace, write_trace
from cpf.scenario import DelaySpec, load_scenario
from cpf.wire import CoordinationPacket
from mission.outputs import write_outputs
from mission.simulate import MissionSetup, run_mission
from cpf.links import GilbertElliott, Trace
from netem.links import LinkPlan, make_channel
from netem.relay import AcousticRelay

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"
EDGES = ((1, 2), (2, 3))


def test_write_then_read_is_bit_exact(tmp_path):
    rows = [(0.1 * k, 1 + k % 2, 2 if k % 2 == 0 else 1, k % 3 != 0, 0.1 + k / 3) for k in range(50)]
    path = tmp_path / "t.csv"
    assert write_trace(path, rows) == 50
    tr = read_trace(path, [(1, 2)])
    back = sorted((t, s, d, ok, dl) for (s, d), e in tr.items()
                  for t, ok, dl in zip(e.t_s, e.delivered, e.delay_s))
    assert back == sorted(rows)


def _relay_run(plan, K=400):
    bus = InMemoryBus()
    got = []
    relay = AcousticRelay(bus, "f", EDGES, plan, 0.1,
                          delay=DelaySpec(fixed_s=0.05, propagation=True))
    bus.subscribe("cpf/f/acoustic/rx/*/*", lambda key, p: got.append((k_now[0], key, p)))
    positions = {1: (0.0, 0.0, 0.0), 2: (150.0, 0.0, 0.0), 3: (300.0, 0.0, 0.0)}
    k_now = [0]
    decisions = []
    for k in range(K):
        k_now[0] = k
        relay.deliver(k)
        for src in (1, 2, 3):
            bus.publish(keys.acoustic_tx("f", src), CoordinationPacket(src, k, k * 0.1, 0.05 * k, 0.5).encode())
        decisions += relay.route(k, positions)
    return got, decisions


def test_a_trace_of_a_gilbert_elliott_run_replays_its_deliveries_exactly(tmp_path):
    got, decisions = _relay_run(LinkPlan(GilbertElliott(p_good_to_bad=0.1, p_bad_to_good=0.3), {}, 4))
    path = tmp_path / "ge.csv"
    write_trace(path, [(d.t_s, d.src, d.dst, d.ok, d.delay_s) for d in decisions])
    replay, again = _relay_run(LinkPlan(Trace(file=str(path)), {}, 99))
    assert 0.3 < sum(d.ok for d in decisions) / len(decisions) < 0.9
    assert replay == got
    assert [d[:4] for d in again] == [d[:4] for d in decisions]


def test_before_the_first_row_and_on_an_edge_without_rows_packets_are_lost(tmp_path):
    path = tmp_path / "t.csv"
    write_trace(path, [(1.0, 1, 2, True, 0.25), (2.0, 1, 2, False, 0.5)])
    forward, backward = (make_channel(Trace(file=str(path)), 0, s, d) for s, d in ((1, 2), (2, 1)))
    assert [forward.trace_delay_s(t) for t in (0.5, 1.5, 2.0)] == [0.0, 0.25, 0.5]
    assert [forward.transmit(t) for t in (0.5, 1.5, 2.0)] == [False, True, False]
    assert backward.trace_delay_s(5.0) == 0.0 and not backward.transmit(5.0)


def _capture_decisions(monkeypatch):
    relays = []
    real = simulate.AcousticRelay

    def make(*args, **kwargs):
        relay = real(*args, **kwargs)
        route, deliver = relay.route, relay.deliver
        relay.decisions = []
        relay.route = lambda k, positions=None: relay.decisions.extend(route(k, positions)) or []
        relay.deliver = lambda k: relay.decisions.extend(deliver(k)) or []
        relays.append(relay)
        return relay

    monkeypatch.setattr(simulate, "AcousticRelay", make)
    return relays


def test_a_mission_replayed_from_its_trace_has_identical_deliveries_and_metrics(tmp_path, monkeypatch):
    base = tmp_path / "ge.yaml"
    base.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper_gilbert.yaml"),
                                    "name": "ge", "duration_s": 60}))
    relays = _capture_decisions(monkeypatch)
    setup = MissionSetup.build(load_scenario(base))
    m1 = write_outputs(setup, run_mission(setup).series, tmp_path / "a")
    d1 = relays[0].decisions
    write_trace(tmp_path / "trace.csv", [(d.t_s, d.src, d.dst, d.ok, d.delay_s) for d in d1])
    replay = tmp_path / "replay.yaml"
    replay.write_text(yaml.safe_dump({"extends": str(base), "name": "ge",
                                      "link": {"model": "trace", "file": "trace.csv"}}))
    setup2 = MissionSetup.build(load_scenario(replay))
    m2 = write_outputs(setup2, run_mission(setup2).series, tmp_path / "b")
    d2 = relays[1].decisions
    assert [d[:4] for d in d2] == [d[:4] for d in d1] and any(not d.ok for d in d1)
    assert relays[1].delivered_to == relays[0].delivered_to
    assert m2 == m1


def test_a_tdma_run_over_the_channel_replays_from_its_trace(tmp_path, monkeypatch):
    """Agents send every tick: the trace of a TDMA run over the physical channel (superseded
    packets lost, slot packets delivered after their air time and propagation) replayed with
    no medium model and the run's neighbour timeout gives the same deliveries and metrics."""
    base = tmp_path / "tdma.yaml"
    base.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper_tdma.yaml"), "name": "tdma",
                                    "duration_s": 60}))
    sc = load_scenario(base)
    relays = _capture_decisions(monkeypatch)
    setup = MissionSetup.build(sc)
    m1 = write_outputs(setup, run_mission(setup).series, tmp_path / "a")
    d1 = relays[0].decisions
    assert {d.reason for d in d1} == {"", "outside_slot"}
    write_trace(tmp_path / "trace.csv", [(d.t_s, d.src, d.dst, d.ok, d.delay_s) for d in d1])
    replay = tmp_path / "replay.yaml"
    replay.write_text(yaml.safe_dump({
        "extends": str(base), "link": {"model": "trace", "file": "trace.csv"},
        "coordination": {"v_L": 0.5, "a1": 1.0, "a2": 1.6, "neighbour_timeout_s": sc.neighbour_timeout_s}}))
    setup2 = MissionSetup.build(load_scenario(replay))
    m2 = write_outputs(setup2, run_mission(setup2).series, tmp_path / "b")
    # the fates (the replay's losses are the trace's: reason 'model'), bar the last tick's,
    # which arrive after the end
    fates = lambda ds: sorted((d.t_s, d.src, d.dst, d.ok) for d in ds if d.t_s < 60.0 - 1e-9)  # noqa: E731
    assert fates(relays[1].decisions) == fates(d1)
    assert relays[1].delivered_to == relays[0].delivered_to
    assert m2 == m1


@pytest.mark.parametrize("content, needle", [
    ("t_s,src,dst,delivered\n0.0,1,2,1\n", "missing column(s) delay_s"),
    ("t_s,src,dst,delivered,delay_s\n1.0,1,2,1,0\n0.5,2,1,1,0\n", "must be sorted by t_s"),
    ("t_s,src,dst,delivered,delay_s\n0.0,1,3,1,0\n", "edge 1-3 is not in graph.edges"),
    ("t_s,src,dst,delivered,delay_s\n0.0,1,2,yes,0\n", "not a number"),
])
def test_a_bad_trace_is_one_line_naming_the_key_and_exit_code_2(tmp_path, content, needle):
    (tmp_path / "bad.csv").write_text(content)
    sc = tmp_path / "s.yaml"
    sc.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"),
                                  "link": {"model": "trace", "file": "bad.csv"}}))
    with pytest.raises(ScenarioError, match="link.file"):
        load_scenario(sc)
    result = CliRunner().invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "o"), "--quiet"])
    assert result.exit_code == 2
    err = result.stderr if hasattr(result, "stderr") else result.output
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and "link.file" in lines[0], err


@pytest.mark.parametrize("key, value", [("frequency_khz", 0), ("bandwidth_hz", -5000),
                                        ("bit_rate_bps", 0)])
def test_a_non_positive_channel_value_is_one_line_naming_the_key_and_exit_code_2(tmp_path, key, value):
    sc = tmp_path / "s.yaml"
    sc.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"),
                                  "link": {"model": "always", "channel": {key: value}}}))
    result = CliRunner().invoke(app, ["simulate", str(sc), "--out", str(tmp_path / "o"), "--quiet"])
    assert result.exit_code == 2
    err = result.stderr if hasattr(result, "stderr") else result.output
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"link.channel.{key}" in lines[0], err


def test_a_tdma_slot_too_short_for_the_air_time_is_refused(tmp_path):
    sc = tmp_path / "s.yaml"
    sc.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"), "link": {
        "model": "always", "channel": {"bit_rate_bps": 80}, "mac": {"type": "tdma", "slot_s": 2.0}}}))
    with pytest.raises(ScenarioError, match="link.mac.slot_s"):
        load_scenario(sc)
    sc.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"), "link": {
        "model": "always", "channel": {"bit_rate_bps": 80}, "delay": {"bit_rate_bps": 100}}}))
    with pytest.raises(ScenarioError, match="bit_rate_bps"):
        load_scenario(sc)
    with pytest.raises(ConfigError):
        read_trace(tmp_path / "none.csv")


def test_unknown_channel_and_mac_keys_are_refused(tmp_path):
    sc = tmp_path / "s.yaml"
    for link, key in (({"model": "always", "channel": {"frequency_hz": 25000}}, "link.channel.frequency_hz"),
                      ({"model": "always", "mac": {"type": "csma"}}, "link.mac.type"),
                      ({"model": "always", "mac": {"type": "tdma", "order": [1, 2]}}, "link.mac.order")):
        sc.write_text(yaml.safe_dump({"extends": str(SCENARIOS / "paper.yaml"), "link": link}))
        with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
            load_scenario(sc)
