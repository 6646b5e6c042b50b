"""Key expressions of the bus, in one place (the in-memory bus and Zenoh use the same keys)."""


def state(fleet: str, vid: int) -> str:
    return f"cpf/{fleet}/v/{vid}/state"


def cmd(fleet: str, vid: int) -> str:
    return f"cpf/{fleet}/v/{vid}/cmd"


def telemetry(fleet: str, vid: int) -> str:
    return f"cpf/{fleet}/v/{vid}/telemetry"


def acoustic_tx(fleet: str, src: int | str) -> str:
    return f"cpf/{fleet}/acoustic/tx/{src}"


def acoustic_idle(fleet: str, src: int | str) -> str:
    """Lockstep only: an agent that does not transmit at a tick (event mode) says so here, so
    netem can close the tick without its packet (no acoustic meaning)."""
    return f"cpf/{fleet}/acoustic/idle/{src}"


def mavlink(fleet: str, vid: int | str, message: str) -> str:
    """A MAVLink message from vehicle vid, as JSON (``cpf.mavlink.to_json``), relayed by its agent."""
    return f"cpf/{fleet}/v/{vid}/mavlink/{message}"


def events(fleet: str, vid: int | str) -> str:
    """A vehicle's mission events (``cpf.wire.EVENT_SCHEMA``: divergence)."""
    return f"cpf/{fleet}/v/{vid}/event"


def acoustic_rx(fleet: str, dst: int | str, src: int | str) -> str:
    return f"cpf/{fleet}/acoustic/rx/{dst}/{src}"


def links(fleet: str) -> str:
    return f"cpf/{fleet}/net/links"


def clock(fleet: str) -> str:
    return f"cpf/{fleet}/clock"


def alive(fleet: str, role: str, vid: int | str | None = None) -> str:
    """Liveliness token of a process: ``cpf/<fleet>/alive/<role>[/<id>]``."""
    return f"cpf/{fleet}/alive/{role}" + (f"/{vid}" if vid is not None else "")


def ctl(fleet: str, what: str) -> str:
    """Queryables: ``cpf/<fleet>/ctl/links`` (link control), ``…/ctl/mission``."""
    return f"cpf/{fleet}/ctl/{what}"


def fleet_name(name: str) -> str:
    """A scenario name made safe as one key-expression chunk."""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
    return safe or "fleet"


def trailing_id(key: str) -> int | None:
    """The id a key ends with (``…/acoustic/rx/<dst>/<src>`` -> src); None if not a number."""
    try:
        return int(key.rsplit("/", 1)[1])
    except (ValueError, IndexError):
        return None
