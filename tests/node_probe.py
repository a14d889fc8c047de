"""One node under test as its own process, and an rclpy probe node beside it over real DDS.

Not a test module (no test_ prefix); the tests import it from the tests folder. The probe
collects every /diagnostics status by name (``status(name)``: level, message, the header's
second and the key/values), publishes and subscribes through the contract's topic keys, and
waits with ``until``, failing as soon as the node under test dies. On leaving, the process gets
SIGINT (its process group) and its output and exit code are kept.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from twip_msgs_py import contract
from twip_msgs_py.qos import qos_profile


class NodeProbe:
    """``with NodeProbe(argv, "probe_name") as p:``: ``argv`` is the command after the Python
    interpreter (``["-m", "twip_drivers.nodes.force_driver", "--ros-args", ...]``)."""

    def __init__(self, argv, name: str, what: str = "the node"):
        self.argv, self.name, self.what = list(argv), name, what
        self.statuses: dict = {}
        self.output = ""
        self.returncode = None

    def __enter__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.proc = subprocess.Popen([sys.executable, *self.argv], env=dict(os.environ),
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, start_new_session=True)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(self.name, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.subscribe("diagnostics", self._on_diagnostics)
        return self

    def __exit__(self, *exc):
        import rclpy
        try:
            self.node.destroy_node()
        finally:
            rclpy.shutdown(context=self.ctx)
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.output = self.proc.communicate(timeout=20)[0]
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.output = self.proc.communicate()[0]
            self.returncode = self.proc.returncode
        return False

    def _on_diagnostics(self, m) -> None:
        for st in m.status:
            self.statuses[st.name] = {"level": st.level, "message": st.message,
                                      "stamp": m.header.stamp.sec,
                                      **{kv.key: kv.value for kv in st.values}}

    def status(self, name: str) -> dict:
        """The newest /diagnostics status ``name`` (empty before the first)."""
        return self.statuses.get(name, {})

    def publisher(self, key: str, msg_class=None):
        """A publisher on the contract's topic ``key`` with its QoS."""
        t = contract.topic(key)
        return self.node.create_publisher(msg_class or t.msg_class(), t.name, qos_profile(t))

    def subscribe(self, key: str, callback, msg_class=None):
        t = contract.topic(key)
        return self.node.create_subscription(msg_class or t.msg_class(), t.name, callback,
                                             qos_profile(t))

    def spin(self, timeout_sec: float = 0.05) -> None:
        self.ex.spin_once(timeout_sec=timeout_sec)

    def spin_for(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.spin()

    def until(self, cond, what: str, timeout: float = 30.0, spin_s: float = 0.05) -> None:
        """Spin until ``cond()``; fail naming ``what`` (and the statuses seen) on a timeout or
        when the node under test exits."""
        t0 = time.monotonic()
        while not cond():
            assert self.proc.poll() is None, f"{self.what} died waiting for {what}"
            assert time.monotonic() - t0 < timeout, \
                f"timed out waiting for {what}: {self.statuses}"
            self.spin(spin_s)
