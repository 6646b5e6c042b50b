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
