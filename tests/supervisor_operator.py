"""The safety_supervisor node as its own process, and an operator node playing its inputs.

Not a test module (no test_ prefix): tests/test_supervisor_node.py and tests/test_cli_safety.py
import it. ``supervisor_and_operator()`` starts the supervisor under sim time and yields the
``Operator``, which publishes every input of one sample at a time (/clock, /imu/data,
/joint_states, both grips, /handrail/intent, /odom) and waits for its /safety/state.
"""
import contextlib
import math
import os
import signal
import subprocess
import sys
import time

from twip_bringup import launcher as L
from twip_msgs_py import contract

T_NS = 25_000_000
SRV = f"/{contract.SUPERVISOR_NODE}/"


class Operator:
    def __init__(self, rclpy, ctx):
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Bool
        from std_srvs.srv import Trigger

        from twip_control.nodes.supervisor import state_from_msg
        from twip_msgs_py import contract
        from twip_msgs_py import convert as cv
        from twip_msgs_py.qos import qos_profile
        self.cv, self.Trigger, self.Bool = cv, Trigger, Bool
        self.node = rclpy.create_node("supervisor_test_operator", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.pubs = {}
        for key in ("clock", "imu", "joint_states", "handrail_left", "handrail_right", "intent",
                    "estop", "hardware_estop", "odom"):
            t = contract.topic(key)
            self.pubs[key] = self.node.create_publisher(t.msg_class(), t.name, qos_profile(t))
        self.states, self.diag = {}, {}
        t = contract.topic("safety_state")
        self.sub = self.node.create_subscription(
            t.msg_class(), t.name, lambda m: self._state(state_from_msg(m)), qos_profile(t))
        t = contract.topic("diagnostics")
        self.sub_d = self.node.create_subscription(
            t.msg_class(), t.name, lambda m: self.diag.update(cv.diagnostics_from_msg(m)),
            qos_profile(t))
        self.k = 0
        self.pitch_deg, self.force, self.v_ff, self.speed = 0.0, 0.0, 0.0, 0.0

    def _state(self, s):
        self.states[s["stamp_ns"]] = s

    def spin(self, t=0.02):
        self.ex.spin_once(timeout_sec=t)

    def spin_for(self, seconds):
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            self.spin()

    def wait(self, cond, what, timeout=15.0):
        t0 = time.monotonic()
        while not cond():
            assert time.monotonic() - t0 < timeout, f"timed out waiting for {what}: {self.diag}"
            self.spin()

    def call(self, name):
        cli = self.node.create_client(self.Trigger, SRV + name)
        self.wait(cli.service_is_ready, f"service {name}")
        fut = cli.call_async(self.Trigger.Request())
        self.wait(fut.done, f"answer of {name}")
        self.node.destroy_client(cli)
        return fut.result()

    def estop(self, on):
        self.pubs["estop"].publish(self.Bool(data=on))

    def hardware_estop(self, on):
        self.pubs["hardware_estop"].publish(self.Bool(data=on))

    def publish_imu(self, s):
        psi = math.radians(self.pitch_deg)
        self.pubs["imu"].publish(self.cv.imu_to_msg(s, self.cv.pitch_yaw_to_quat(psi, 0.0),
                                                    (0.0, 0.0, 0.0)))

    def publish_sample(self, s, imu=True):
        """/clock and every input of the sample stamped ``s`` (the IMU only with ``imu``)."""
        cv = self.cv
        self.pubs["clock"].publish(cv.clock_to_msg(s))
        if imu:
            self.publish_imu(s)
        self.pubs["joint_states"].publish(cv.joints_to_msg("joint_states", s, position=(0, 0),
                                                           velocity=(0, 0)))
        for side in ("left", "right"):
            self.pubs[f"handrail_{side}"].publish(cv.force_to_msg(f"handrail_{side}", s,
                                                                  self.force))
        self.pubs["intent"].publish(cv.intent_to_msg(cv.IntentSample(s, 0.0, 0.0, self.v_ff)))
        self.pubs["odom"].publish(cv.odom_to_msg("odom", cv.OdomSample(s, 0, 0, 0, self.speed,
                                                                       0)))

    def step(self, imu=True):
        """Publish sample k; return its /safety/state (decided paired, or late without IMU)."""
        s = self.k * T_NS
        self.publish_sample(s, imu=imu)
        self.k += 1
        want = s if imu else s - T_NS  # without IMU, sample k is decided at the clock of k+1
        self.wait(lambda: want in self.states, f"/safety/state of stamp {want}")
        return self.states[want]

    def run(self, n, **kw):
        return [self.step(**kw) for _ in range(n)]



@contextlib.contextmanager
def supervisor_and_operator():
    import rclpy
    proc = subprocess.Popen([sys.executable, "-m", "twip_control.nodes.supervisor",
                             "--ros-args", "-p", "use_sim_time:=true",
                             "-p", "diagnostics_period:=0.05"], env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    o = Operator(rclpy, ctx)
    o.proc = proc
    try:
        o.wait(lambda: o.diag.get("safety_supervisor", {}).get("ready") == "1",
               "the supervisor to report ready", 30.0)
        yield o
    finally:
        o.node.destroy_node()  # its endpoints leave the graph now, not at the lease's end
        rclpy.shutdown(context=ctx)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        out = proc.communicate(timeout=20)[0]
        assert L.clean_exit(proc.returncode), out
        assert "Traceback" not in out, out
