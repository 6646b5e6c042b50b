"""keys.parse reads back every key the builders make, and nothing else."""

import pytest

from cpf import keys
from cpf.keys import Key


@pytest.mark.parametrize("key, parsed", [
    (keys.state("paper", 1), Key("paper", "state", vehicle=1)),
    (keys.cmd("paper", 2), Key("paper", "cmd", vehicle=2)),
    (keys.telemetry("paper", 3), Key("paper", "telemetry", vehicle=3)),
    (keys.events("paper", 4), Key("paper", "event", vehicle=4)),
    (keys.disturb("paper", 5), Key("paper", "disturb", vehicle=5)),
    (keys.mavlink("paper", 6, "ODOMETRY"), Key("paper", "mavlink", vehicle=6, name="ODOMETRY")),
    (keys.acoustic_tx("paper", 7), Key("paper", "acoustic_tx", src=7)),
    (keys.acoustic_idle("paper", 8), Key("paper", "acoustic_idle", src=8)),
    (keys.acoustic_rx("paper", 2, 1), Key("paper", "acoustic_rx", dst=2, src=1)),
    (keys.links("paper"), Key("paper", "links")),
    (keys.clock("paper"), Key("paper", "clock")),
    (keys.alive("paper", "netem"), Key("paper", "alive", name="netem")),
    (keys.alive("paper", "agent", 3), Key("paper", "alive", vehicle=3, name="agent")),
    (keys.ctl("paper", "recorder"), Key("paper", "ctl", name="recorder")),
])
def test_parse_reads_back_what_the_builders_make(key, parsed):
    assert keys.parse(key) == parsed


@pytest.mark.parametrize("key", [
    "", "cpf", "cpf/paper", "cpf//v/1/state", "other/paper/v/1/state",
    "cpf/paper/v/x/state", "cpf/paper/v/-1/state", "cpf/paper/v/ 1/state", "cpf/paper/v/١/state",
    "cpf/paper/v/1/unknown", "cpf/paper/v/1", "cpf/paper/v/1/state/extra",
    "cpf/paper/v/1/mavlink", "cpf/paper/v/1/mavlink/", "cpf/paper/v/*/telemetry",
    "cpf/paper/acoustic/tx", "cpf/paper/acoustic/tx/a", "cpf/paper/acoustic/rx/1",
    "cpf/paper/acoustic/rx/1/x", "cpf/paper/acoustic/other/1", "cpf/paper/net", "cpf/paper/net/other",
    "cpf/paper/clock/1", "cpf/paper/alive", "cpf/paper/alive/agent/x", "cpf/paper/ctl",
    "cpf/paper/anything/else",
])
def test_parse_refuses_keys_of_another_shape(key):
    assert keys.parse(key) is None


def test_sender_id_is_the_acoustic_source():
    assert keys.sender_id(keys.acoustic_rx("f", 3, 12)) == 12
    assert keys.sender_id(keys.acoustic_tx("f", 4)) == 4
    assert keys.sender_id(keys.acoustic_idle("f", 5)) == 5
    assert keys.sender_id(keys.telemetry("f", 5)) is None
    assert keys.sender_id("cpf/f/acoustic/rx/3/junk") is None
