"""The launcher's process handling, with plain Python child processes (no ROS): a node that
ends by its teardown alarm is a clean exit, a failing node's reason comes with NodeDied, a
second Ctrl-C while stopping does not leave nodes running, a failing log sink does not stop
the reading of a node's output, and a start that fails part-way stops what it started."""
import os
import signal
import sys
import threading
import time

import pytest

from twip_bringup import launcher as L

PY = sys.executable


def _graph(children, **kw):
    specs = [L.NodeSpec(n, "p", n, "m") for n in children]
    return L.Graph(specs, lambda s: [PY, "-c", children[s.name]], **kw)


def _gone(g):
    return all(p.poll() is not None for p in g.procs.values())


def test_a_teardown_alarm_is_a_clean_exit_and_a_failure_carries_its_reason():
    g = _graph({"plant_sim": "import os, signal, time; print('record written', flush=True); "
                             "time.sleep(0.2); os.kill(os.getpid(), signal.SIGALRM)"},
               log=lambda line: None)
    with g:
        assert g.wait_exit("plant_sim", timeout=10) == 0  # as stop() counts it
    g = _graph({"plant_sim": "import sys; print('x=5 is outside the range [0, 1]', "
                             "flush=True); sys.exit(2)"}, log=lambda line: None)
    with g:
        with pytest.raises(L.NodeDied) as e:
            g.wait_exit("plant_sim", timeout=10)
    assert e.value.code == 2 and e.value.tail == ["x=5 is outside the range [0, 1]"]


def test_a_second_ctrl_c_while_stopping_leaves_no_node_running():
    g = _graph({"a": "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                     "print('up', flush=True); time.sleep(60)"}, log=lambda line: None)
    g.start()
    try:
        t0 = time.monotonic()
        while not g.tails["a"] and time.monotonic() - t0 < 10:
            time.sleep(0.02)
        threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        g.stop(grace=1.0)  # SIGINT is ignored by the child: SIGTERM ends it
        assert _gone(g)
    finally:
        for p in g.procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)


def test_a_failing_log_sink_does_not_stop_reading_a_node_s_output(tmp_path):
    def broken(line):
        raise BrokenPipeError(32, "Broken pipe")  # `twip launch | head` once head exited
    n = 20000  # far more than a pipe holds (64 KB): the child blocks if nobody reads
    g = _graph({"plant_sim": f"for i in range({n}): print('line', i, flush=True)"},
               log=broken, log_dir=tmp_path)
    with g:
        assert g.wait_exit("plant_sim", timeout=20) == 0
        g.drain_output("plant_sim")
    lines = (tmp_path / "plant_sim.log").read_text().splitlines()
    assert len(lines) == n and lines[-1] == f"line {n - 1}"


def test_a_start_that_fails_part_way_stops_the_nodes_it_started():
    children = {"a": "import time; time.sleep(60)", "b": None}
    specs = [L.NodeSpec(n, "p", n, "m") for n in children]

    def argv(spec):
        if spec.name == "b":
            return ["/nonexistent/twip-node"]  # Popen raises FileNotFoundError
        return [PY, "-c", children[spec.name]]
    g = L.Graph(specs, argv, log=lambda line: None)
    with pytest.raises(FileNotFoundError):
        with g:
            pass
    assert list(g.procs) == ["a"] and _gone(g)


def test_a_node_whose_launcher_is_killed_stops_by_itself(tmp_path):
    """The nodes run in their own sessions, so a launcher killed by SIGKILL (or a closed
    terminal) cannot stop them: with TWIP_PARENT_PID (set by Graph) a node's spin loop checks
    its parent (node_tools.parent_watch) and stops once it is gone."""
    import subprocess
    node = ("import time; from twip_msgs_py.node_tools import parent_watch; gone = parent_watch()\n"
            "t0 = time.monotonic()\n"
            "while not gone() and time.monotonic() - t0 < 30: time.sleep(0.01)\n"
            "print('stopped', time.monotonic() - t0, flush=True)")
    launcher = ("import os, subprocess, sys\n"
                f"env = {{**os.environ, 'TWIP_PARENT_PID': str(os.getpid())}}\n"
                f"c = subprocess.Popen([sys.executable, '-c', {node!r}], env=env, "
                f"stdout=open({str(tmp_path / 'out')!r}, 'w'), start_new_session=True)\n"
                "print(c.pid, flush=True)\n"
                "os._exit(0)  # as if killed: nothing stops the child")
    pid = int(subprocess.run([PY, "-c", launcher], capture_output=True, text=True,
                             timeout=30, check=True).stdout.split()[0])
    t0 = time.monotonic()
    while os.path.exists(f"/proc/{pid}") and time.monotonic() - t0 < 10:
        time.sleep(0.05)
    alive = os.path.exists(f"/proc/{pid}")
    if alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, "the orphaned node kept running"
    out = (tmp_path / "out").read_text().split()
    assert out[0] == "stopped" and float(out[1]) < 5.0, out


def test_without_the_variable_a_node_never_thinks_itself_orphaned(monkeypatch):
    from twip_msgs_py.node_tools import PARENT_ENV, parent_watch
    monkeypatch.delenv(PARENT_ENV, raising=False)
    assert parent_watch()() is False
    monkeypatch.setenv(PARENT_ENV, str(os.getppid()))
    assert parent_watch()() is False  # our own parent is alive
