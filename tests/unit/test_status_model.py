"""``cpf gs status``'s model of a fleet, without a bus: typed telemetry in, counted refusals,
the vehicles a snapshot shows."""

import orjson

from cpf import keys
from ground_station.status import FleetModel

TEL = {"vehicle": 2, "k": 5, "t_s": 0.5, "gamma": 81, "gamma_dot": 0.5, "z": 0.0,
       "p_ned_m": [1.0, 2.0, 3.0], "e_norm_m": 2.5, "heard": [1], "ages_s": {"1": 0.1, "3": 0.3},
       "estimator": "symmetric", "transmit_mode": "periodic", "packets_sent": 6}


def test_telemetry_fills_the_vehicle_row_and_junk_is_counted():
    model = FleetModel("f")
    model.on_alive(keys.alive("f", "agent", 2), True)
    model.on_alive(keys.alive("f", "plant", 2), True)
    model.on_telemetry(keys.telemetry("f", 2), orjson.dumps(TEL), now_s=10.0)
    model.on_telemetry(keys.telemetry("f", 3), orjson.dumps(TEL), now_s=10.0)      # key says 3
    model.on_telemetry(keys.telemetry("f", 2), orjson.dumps({**TEL, "heard": 5}), now_s=10.0)
    model.on_telemetry(keys.telemetry("f", 2), orjson.dumps({**TEL, "ages_s": {"x": 1.0}}), now_s=10.0)
    model.on_telemetry(keys.telemetry("f", 2), b"\x00", now_s=10.0)
    model.on_event(keys.events("f", 2), orjson.dumps(
        {"event": "finished", "t_s": 1.0, "vehicle": 2, "what": "10 ticks"}))
    assert model.rejected == {"key_mismatch": 1, "ages_key": 1}
    assert model.decoder.rejected == {"unfit": 1, "not_json_object": 1}
    vehicles = {v.vehicle: v for v in model.vehicles(set(model.tokens), model.seen_agents, 11.5)}
    assert set(vehicles) == {1, 2, 3}                  # 1 and 3: named in 2's table
    two = vehicles[2]
    assert two.alive and two.plant_alive and not two.lost and two.outcome == "finished"
    assert (two.k, two.gamma, two.heard, two.ages_s) == (5, 81.0, (1,), {1: 0.1, 3: 0.3})
    assert isinstance(two.gamma, float) and two.telemetry_age_s == 1.5
    assert two.packets_saved == 0.0 and vehicles[1].lost and vehicles[1].k is None
    assert list(model.gamma[2]) == [5]


def _fleet_snapshot(**extra):
    from ground_station.status import FleetStatus, VehicleStatus

    vs = tuple(VehicleStatus(vehicle=i, alive=i != 2, lost=i == 2, plant_alive=True, k=12345,
                             t_s=1234.5, gamma=812.3456, gamma_dot=0.5, e_norm_m=2.345,
                             heard=tuple(j for j in (1, 3) if j != i),
                             ages_s={j: (0.1 if j != 2 else 12.34) for j in (1, 2, 3) if j != i},
                             overruns=3, late_ms=1.5, packets_sent=12000, transmit_mode="periodic",
                             estimator="symmetric") for i in (1, 2, 3))
    return FleetStatus(fleet="paper", endpoints=("tcp/127.0.0.1:7447",), vehicles=vs,
                       netem_alive=True, recorder_alive=True,
                       link_model="periodic: period_s=30, down_fraction=0.2", **extra)


def _text(snap, width: int) -> str:
    import io

    from rich.console import Console

    console = Console(width=width, file=io.StringIO(), record=True, color_system=None)
    console.print(snap.renderable())
    return console.export_text()


def test_status_reads_at_80_columns():
    """Issue 25 item 7: per vehicle id, alive/LOST, k, |e| and link state, none cut to '…'."""
    text = _text(_fleet_snapshot(), 80)
    assert "…" not in text and max(len(line) for line in text.splitlines()) <= 80
    rows = {line.split("│")[1].strip(): line for line in text.splitlines()
            if line.startswith("│") and line.split("│")[1].strip().isdigit()}
    assert set(rows) == {"1", "2", "3"}
    for vid, row in rows.items():
        assert ("LOST" if vid == "2" else "alive") in row and "12345" in row and "2.345" in row
        assert "hears" in row
    assert "silent 2 (12.3 s)" in rows["1"]
    for width in (100, 120, 140):                   # and as wide as the terminal allows
        text = _text(_fleet_snapshot(), width)
        assert "…" not in text and max(len(line) for line in text.splitlines()) <= width
    wide = _text(_fleet_snapshot(), 200)            # room for every column
    assert "812.3456" in wide and "overruns" in wide and "periodic 12000" in wide


def test_alarms_in_the_status_model_and_table():
    from ground_station.alarms import AlarmRules

    model = FleetModel("f", AlarmRules(e_norm_max_m=5.0, process_lost=True))
    model.on_alive(keys.alive("f", "agent", 2), True)
    model.on_liveliness(keys.alive("f", "agent", 2), True)
    model.on_telemetry(keys.telemetry("f", 2), orjson.dumps({**TEL, "e_norm_m": 8.9}), now_s=1.0)
    snap = _fleet_snapshot(**model.alarm_snapshot())
    assert [a.what for a in snap.alarms] == ["|e| of vehicle 2 = 8.9 m > 5 m"]
    assert "ALARM since t = 0.5 s: |e| of vehicle 2 = 8.9 m > 5 m" in _text(snap, 80)
    model.on_telemetry(keys.telemetry("f", 2), orjson.dumps({**TEL, "k": 6, "t_s": 0.6}), now_s=1.1)
    snap = _fleet_snapshot(**model.alarm_snapshot())
    assert snap.alarms == () and "cleared at t = 0.6 s: |e| of vehicle 2 back to 2.5 m" in _text(snap, 80)
    assert snap.to_dict()["alarms"]["events"][1]["state"] == "cleared"
