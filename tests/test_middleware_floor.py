"""The middleware-floor skeleton (twip_bringup.middleware_floor): its processes have the real
graph's topics, and it answers every lockstep sample. Its speed is `twip bench --only floor`'s
figure, not asserted here."""
import threading
import time

from twip_bringup import launcher as L
from twip_bringup import middleware_floor as F
from twip_msgs_py import contract


def _contract_names(names_and_types):
    known = {t.name for t in contract.TOPICS.values()}
    return {name for name, _types in names_and_types if name in known}


def test_the_skeleton_has_the_real_graphs_topics_per_node(tmp_path):
    import rclpy
    from rclpy._rclpy_pybind11 import NodeNameNonExistentError
    result = {}

    def run():
        try:
            result["run"] = L.run_graph("walk_assist", "lockstep", run_dir=tmp_path,
                                        duration_s=10.0, log=lambda line: None)
        except Exception as e:  # noqa: BLE001 - reported by the assertion below
            result["error"] = e

    th = threading.Thread(target=run, daemon=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    real = {}
    try:
        node = rclpy.create_node("floor_topology_probe", context=ctx)
        th.start()
        t0 = time.monotonic()
        # the union over the run: a node creates its endpoints while it starts, one by one,
        # and destroys them when it stops
        while th.is_alive() and time.monotonic() - t0 < 120:
            present = set(node.get_node_names())
            for name in F.ROLES:
                if name not in present:
                    continue
                try:  # a node seen a moment ago may have left the graph since
                    s_now = node.get_subscriber_names_and_types_by_node(name, "/")
                    p_now = node.get_publisher_names_and_types_by_node(name, "/")
                except NodeNameNonExistentError:
                    continue
                subs, pubs = real.setdefault(name, (set(), set()))
                subs |= _contract_names(s_now)
                pubs |= _contract_names(p_now)
            time.sleep(0.05)
    finally:
        th.join(timeout=120)
        rclpy.shutdown(context=ctx)
    assert "error" not in result, result.get("error")
    assert set(real) == set(F.ROLES), f"not seen: {set(F.ROLES) - set(real)}"
    for name, role in F.ROLES.items():
        subs = {contract.topic(k).name for k in role.awaited + role.newest}
        if role.sim_time:
            subs.add(contract.topic("clock").name)
        pubs = {contract.topic(k).name for k in role.outputs + role.events + ("diagnostics",)}
        assert subs == real[name][0], f"{name} subscribes to: skeleton {subs}, real {real[name][0]}"
        assert pubs == real[name][1], f"{name} publishes: skeleton {pubs}, real {real[name][1]}"


import pytest  # noqa: E402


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
    with pytest.raises(ValueError, match="mode='fast'"):
        F.run("fast", 100)
    with pytest.raises(ValueError, match="samples=5"):
        F.run("lockstep", 5)
    with pytest.raises(ValueError, match="topology='ring'"):
        F.run("lockstep", 100, "ring")
    assert F.main(["no_such_node", "lockstep", "10", "graph"]) == 2
    assert F.main(["safety_supervisor", "lockstep", "10", "minimal"]) == 2


def test_the_minimal_skeleton_is_the_graphs_control_path():
    """Every process of the minimal skeleton is a node of the graph that pairs a subset of the
    same inputs, and its messages are a subset of the graph skeleton's."""
    for name, role in F.MINIMAL_ROLES.items():
        full = F.ROLES[name]
        assert set(role.awaited) <= set(full.awaited) and set(role.outputs) <= set(full.outputs)
        assert role.sim_time == full.sim_time
