from cpf.bus import InMemoryBus, key_matches


def test_key_matching_follows_zenoh_wildcards():
    assert key_matches("cpf/f/acoustic/tx/*", "cpf/f/acoustic/tx/3")
    assert not key_matches("cpf/f/acoustic/tx/*", "cpf/f/acoustic/tx/3/x")
    assert key_matches("cpf/**", "cpf/f/v/1/state")
    assert key_matches("cpf/f/**/state", "cpf/f/v/1/state")
    assert not key_matches("cpf/g/**", "cpf/f/v/1/state")


def test_in_memory_bus_delivers_in_order_to_matching_subscribers():
    bus, got = InMemoryBus(), []
    bus.subscribe("a/*", lambda k, p: got.append((k, p)))
    bus.subscribe("b/**", lambda k, p: got.append(("b", p)))
    for i in range(3):
        bus.publish(f"a/{i}", bytes([i]))
    bus.publish("b/x/y", b"z")
    bus.publish("c", b"none")
    assert got == [("a/0", b"\0"), ("a/1", b"\1"), ("a/2", b"\2"), ("b", b"z")]


# ---- the in-memory bus as the process loops use it (drain, wait_until, liveliness, queries)

import threading  # noqa: E402

from cpf.bus import Bus  # noqa: E402


def _in_thread(target):
    """Run target() in a thread; returns (thread, result list)."""
    out: list = []
    thread = threading.Thread(target=lambda: out.append(target()), daemon=True)
    thread.start()
    return thread, out


def test_in_memory_bus_has_the_interface_the_process_loops_use():
    for name in ("publish", "subscribe", "drain", "wait_until", "declare_token", "watch_alive",
                 "alive", "queryable"):
        assert callable(getattr(InMemoryBus(), name)), name
        assert hasattr(Bus, name)


def test_a_handler_runs_on_its_subscribers_thread_once_it_drains():
    bus, got, ran_on = InMemoryBus(), [], []
    subscribed = threading.Event()

    def loop():
        bus.subscribe("a/*", lambda k, p: (got.append(p), ran_on.append(threading.get_ident())))
        subscribed.set()
        return bus.wait_until(lambda: len(got) == 3, 10.0), threading.get_ident()

    thread, out = _in_thread(loop)
    subscribed.wait(10)
    for i in range(3):
        bus.publish(f"a/{i}", bytes([i]))          # from this thread: queued for the loop's
    thread.join(10)
    ok, loop_id = out[0]
    assert ok and got == [b"\0", b"\1", b"\2"] and set(ran_on) == {loop_id}


def test_drain_waits_for_data_up_to_its_timeout():
    bus = InMemoryBus()
    bus.subscribe("x", lambda k, p: None)
    assert bus.drain() == 0 and bus.drain(0.01) == 0
    thread, out = _in_thread(lambda: bus.drain(0.2))
    bus.publish("x", b"1")                        # owner is this thread: delivered at once
    thread.join(10)
    assert out == [0]                             # nothing was queued for the other thread


def test_wait_until_gives_up_on_stop_and_on_its_guard():
    bus, stop = InMemoryBus(), threading.Event()
    assert not bus.wait_until(lambda: False, 0.05)
    stop.set()
    assert not bus.wait_until(lambda: False, 60.0, stop)
    assert bus.wait_until(lambda: True, 0.0, stop)


def test_liveliness_tokens_come_and_go_and_close_withdraws_a_threads_tokens():
    bus = InMemoryBus()
    bus.watch_alive("cpf/f/alive/**")
    token = bus.declare_token("cpf/f/alive/agent/1")
    thread, _ = _in_thread(lambda: bus.declare_token("cpf/f/alive/netem"))
    thread.join(10)
    assert bus.alive("cpf/f/alive/**") == {"cpf/f/alive/agent/1", "cpf/f/alive/netem"}
    assert bus.alive("cpf/f/alive/agent/*") == {"cpf/f/alive/agent/1"}
    token.undeclare()
    assert bus.alive("cpf/f/alive/agent/*") == set()
    bus.declare_token("cpf/f/alive/plant/1")
    bus.close()                                   # this thread's process leaves
    assert bus.alive("cpf/f/alive/**") == {"cpf/f/alive/netem"}


def test_a_query_is_answered_on_the_queryables_thread():
    bus, answered_on = InMemoryBus(), []
    served = threading.Event()
    done = threading.Event()

    def loop():
        bus.queryable("cpf/f/ctl/links", lambda k, p: (answered_on.append(threading.get_ident()),
                                                       b"re:" + p)[1])
        served.set()
        bus.wait_until(done.is_set, 10.0)
        return threading.get_ident()

    thread, out = _in_thread(loop)
    served.wait(10)
    assert bus.query("cpf/f/ctl/links", b"show") == [b"re:show"]
    assert bus.query("cpf/f/ctl/other") == []
    done.set()
    thread.join(10)
    assert answered_on == out


def test_publish_many_delivers_as_publish_does_in_turn():
    bus = InMemoryBus()
    got = []
    bus.subscribe("a/*", lambda k, p: got.append((k, p)))
    bus.publish("a/1", b"0")                                # a key seen before, and new ones
    bus.publish_many(["a/1", "a/2", "b/1", "a/1"], [b"1", b"2", b"3", b"4"])
    assert got == [("a/1", b"0"), ("a/1", b"1"), ("a/2", b"2"), ("a/1", b"4")]
    assert bus.delivered == 4
