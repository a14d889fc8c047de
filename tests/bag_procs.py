"""Process helpers for the bag/replay/teleop tests: real recorder and publisher processes.

Not a test module (no test_ prefix); the tests import it from the tests folder.
"""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
PY = sys.executable


def start_recorder(bag_dir, *params: str, env=None, debug=False) -> subprocess.Popen:
    """The recorder node as its own process (``-p name:=value`` for each of ``params``);
    ``debug``: its debug log, which says ``matched <topic>`` when a subscription matches."""
    args = [PY, "-m", "twip_bringup.nodes.recorder", "--ros-args",
            "-p", f"output_dir:={bag_dir}"]
    for p in params:
        args += ["-p", p]
    if debug:
        args += ["--log-level", "recorder:=debug"]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True)


def stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout=15.0) -> str:
    """Signal a process started by a test, wait for it and return its output."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ""


def stop_pumped(proc: subprocess.Popen, pump, timeout=15.0) -> None:
    """SIGINT a process whose output a ``pump`` thread reads (so not ``stop``, which reads it
    too), wait for it (SIGKILL after ``timeout``), then join the thread."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    pump.join(timeout=5)


def record_synthetic(tmp: pathlib.Path, samples=600, rate=300.0, seed=1, name="run",
                     params=(), run_info="synthetic test run"):
    """Record one synthetic run: returns (bag folder, published arrays).

    No reliable sample may be lost to discovery: the publisher waits until it sees the recorder
    on every topic, and then until the recorder says its subscription matched the publisher on
    every topic (DDS matches the two sides independently; a reliable, volatile reader that has
    not matched the writer yet drops what arrives)."""
    import threading
    from bag_synth_pub import TOPICS
    from twip_msgs_py import contract
    bag = tmp / name
    npz = tmp / f"{name}.npz"
    rec = start_recorder(bag, f"run_info:={run_info}", *params, debug=True)
    rec_lines: list = []
    pump = threading.Thread(target=lambda: rec_lines.extend(iter(rec.stdout.readline, "")),
                            daemon=True)
    pump.start()
    try:
        pub = subprocess.Popen([PY, str(HERE / "bag_synth_pub.py"), "--out", str(npz),
                                "--samples", str(samples), "--rate", str(rate), "--seed",
                                str(seed), "--go-stdin"], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            names = [contract.topic(k).name for k in TOPICS]
            wait_for(lambda: all(any(f"matched {n}" in ln for ln in list(rec_lines))
                                 for n in names) or pub.poll() is not None, timeout=30,
                     what="the recorder matching every publisher")
            if pub.poll() is None:
                pub.stdin.write("go\n")
                pub.stdin.flush()
            out, err = pub.communicate(timeout=60)
        finally:
            if pub.poll() is None:
                pub.kill()
                pub.wait()
        assert pub.returncode == 0, err + out
    finally:
        stop_pumped(rec, pump)
    assert rec.returncode == 0, "".join(rec_lines)
    return bag, dict(np.load(npz))


def wait_for(pred, timeout=20.0, what="condition"):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def env_with(**kw) -> dict:
    e = dict(os.environ)
    e.update({k: str(v) for k, v in kw.items()})
    return e


class JsonLines:
    """Collect the JSON lines a child process prints (a reader thread; never blocks the child)."""

    def __init__(self, args, env=None, **popen):
        import json
        import threading
        self.items, self._lock = [], threading.Lock()
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=env, start_new_session=True, **popen)

        def pump():
            for line in self.proc.stdout:
                try:
                    item = json.loads(line)
                except ValueError:
                    continue
                with self._lock:
                    self.items.append(item)

        self._t = threading.Thread(target=pump, daemon=True)
        self._t.start()

    def snapshot(self):
        with self._lock:
            return list(self.items)

    def latest(self, key):
        for it in reversed(self.snapshot()):
            if it.get("key") == key:
                return it
        return None

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        return self.proc.stderr.read() if self.proc.stderr else ""


def drain_pty(master: int, sink: list) -> None:
    """Read a pty master in a thread until the child side closes (keeps the child unblocked)."""
    import threading

    def pump():
        while True:
            try:
                data = os.read(master, 1024)
            except OSError:  # EIO: the child side closed
                return
            if not data:
                return
            sink.append(data.decode(errors="replace"))

    threading.Thread(target=pump, daemon=True).start()
