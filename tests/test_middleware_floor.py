"""The middleware-floor skeleton (twip_bringup.middleware_floor): its processes have the real
graph's endpoints, and it answers every lockstep sample. Its speed is `twip bench --only floor`'s
figure, not asserted here."""
import collections
import threading
import time

import pytest

from twip_bringup import launcher as L
from twip_bringup import middleware_floor as F
from twip_msgs_py import contract


class _Seen(Exception):
    """Raised from the run's poll hook once the probe's view is complete and steady."""


STEADY_S = 3.0  # wall s the probe's view must stay unchanged, all nodes in it, before it counts


def _endpoints_while(run, names):
    """{node: Counter of (pub|sub, topic, type, reliability, durability)} of the contract topics,
    the most of each seen while ``run(every)`` goes on in a thread (a node creates its endpoints
    one by one while it starts and destroys them when it stops). ``every`` is the run's poll
    hook: it ends the run once every node of ``names`` is seen and the view has not changed for
    STEADY_S, so the run lasts as long as this machine's discovery needs, no longer."""
    import rclpy
    result = {}
    started, steady = threading.Event(), threading.Event()

    def every(graph=None):  # run_graph passes its graph: counts once sample 0 is out
        if graph is not None and not graph.run_started.is_set():
            return
        started.set()
        if steady.is_set():
            raise _Seen()

    def target():
        try:
            result["run"] = run(every)
        except _Seen:
            result["run"] = "steady"
        except Exception as e:  # noqa: BLE001 - reported by the assertion below
            result["error"] = e

    th = threading.Thread(target=target, daemon=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    seen = collections.defaultdict(collections.Counter)
    try:
        node = rclpy.create_node("floor_endpoint_probe", context=ctx)
        th.start()
        t0 = t_change = time.monotonic()
        t_started = None
        while th.is_alive() and time.monotonic() - t0 < 120:
            now = collections.defaultdict(collections.Counter)
            for t in contract.TOPICS.values():
                for side, infos in (("pub", node.get_publishers_info_by_topic(t.name)),
                                    ("sub", node.get_subscriptions_info_by_topic(t.name))):
                    for i in infos:
                        if i.node_name in names:
                            now[i.node_name][(side, t.name, i.topic_type,
                                              i.qos_profile.reliability.name,
                                              i.qos_profile.durability.name)] += 1
            before = {n: c.copy() for n, c in seen.items()}
            for n, c in now.items():
                seen[n] |= c
            now_s = time.monotonic()
            if t_started is None and started.is_set():
                t_started = now_s
            if dict(seen) != before:
                t_change = now_s
            elif (set(seen) == set(names) and t_started is not None
                  and now_s - max(t_change, t_started) >= STEADY_S):
                steady.set()
            time.sleep(0.05)
    finally:
        th.join(timeout=120)
        rclpy.shutdown(context=ctx)
    assert "error" not in result, result.get("error")
    assert result.get("run") == "steady", "the run ended before the probe's view was steady"
    return dict(seen)


def test_the_skeleton_has_the_real_graphs_endpoints_per_node(tmp_path):
    # each run lasts until the probe's view is complete and steady (a fixed 10 s, about 2 s wall,
    # real run once missed the steering node's endpoints in a full make test)
    names = set(F.ROLES)
    real = _endpoints_while(lambda every: L.run_graph(
        "walk_assist", "lockstep", run_dir=tmp_path, duration_s=60.0, log=lambda line: None,
        every=every), names)
    skeleton = _endpoints_while(lambda every: F.run("lockstep", 4000, every=every), names)
    assert set(real) == names and set(skeleton) == names
    for name in sorted(names):
        extra, missing = skeleton[name] - real[name], real[name] - skeleton[name]
        assert not extra and not missing, f"{name}: skeleton has {dict(extra)} more and " \
                                          f"{dict(missing)} fewer endpoints than the real node"
    # and ROLES says what the skeleton does: each awaited/newest key subscribed, output published
    for name, role in F.ROLES.items():
        subs = {k[1] for k in skeleton[name] if k[0] == "sub"}
        pubs = {k[1] for k in skeleton[name] if k[0] == "pub"}
        assert {contract.topic(k).name for k in role.awaited + role.newest} <= subs, name
        assert {contract.topic(k).name for k in role.outputs + role.events} <= pubs, name


@pytest.mark.parametrize("topology", ["graph", "minimal"])
def test_the_skeleton_answers_every_lockstep_sample_and_reports_its_figures(topology):
    res = F.run("lockstep", 120, topology)
    assert res["mode"] == "lockstep"
    assert res["samples"] == 120 and res["unanswered"] == 0, res
    assert res["latency_ms"]["n"] == 120 - F.WARMUP
    assert 0.0 < res["latency_ms"]["p50"] <= res["latency_ms"]["p99"] <= res["latency_ms"]["max"]
    # lockstep: each sample leaves only when the previous one is answered, so the run's wall
    # time is at least the sum of the latencies
    assert res["wall_s"] >= 100 * res["latency_ms"]["p50"] * 1e-3 * 0.5
    assert abs(res["rtf"] - 120 * 0.025 / res["wall_s"]) < 1e-9


def test_the_skeleton_refuses_bad_arguments_naming_them():
    from twip_sim.nodes import plant_sim
    assert F.MODES == plant_sim.MODES
    with pytest.raises(ValueError, match="mode='fast'"):
        F.run("fast", 100)
    with pytest.raises(ValueError, match="samples=5"):
        F.run("lockstep", 5)
    with pytest.raises(ValueError, match="topology='ring'"):
        F.run("lockstep", 100, "ring")
    assert F.main(["no_such_node", "lockstep", "100", "graph"]) == 2
    assert F.main(["safety_supervisor", "lockstep", "100", "minimal"]) == 2
    assert F.main(["mixer", "lockstep", "20", "graph"]) == 2  # not more than the warm-up


def test_the_minimal_skeleton_is_the_graphs_control_path():
    """Every process of the minimal skeleton is a node of the graph that pairs a subset of the
    same inputs, and its messages are a subset of the graph skeleton's."""
    for name, role in F.MINIMAL_ROLES.items():
        full = F.ROLES[name]
        assert set(role.awaited) <= set(full.awaited) and set(role.outputs) <= set(full.outputs)
        assert role.sim_time == full.sim_time


def test_skeleton_messages_are_the_converters_and_carry_the_stamp():
    for key in {k for r in F.ROLES.values() for k in r.outputs} | {"diagnostics"}:
        m = F.stamp(key, F.sample_msg(key), 1_234_567_890_123)
        assert isinstance(m, contract.topic(key).msg_class())
        assert F.stamp_ns_of(key, m) == 1_234_567_890_123
