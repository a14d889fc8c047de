"""While the motors get 0 V (the mixer gates them: idle or armed on the robot, a fall, a
stale-IMU stop) the controllers hold their start state instead of winding up on an output that
is not applied (safety.applied_voltage). A real cascade process over real DDS; this test plays
the drivers, the intent and the mixer, and holds the robot still at 2 deg of pitch."""
import math

from node_probe import NodeProbe
from twip_msgs_py import convert as cv

T_NS = 25_000_000


def test_the_cascade_does_not_wind_up_while_the_motors_get_zero_volts():
    volts = {}
    with NodeProbe(["-m", "twip_control.nodes.cascade", "--ros-args", "-p",
                    "use_sim_time:=true"], "loops_hold_probe", "the cascade") as p:
        pubs = {key: p.publisher(key) for key in
                ("clock", "imu", "joint_states", "intent", "device_motor_cmd")}
        p.subscribe("balance_voltage", lambda m: volts.__setitem__(
            *cv.voltage_from_msg(m, "balance_voltage")))
        p.subscribe("odom", lambda m: None)
        p.until(lambda: p.status("cascade") and all(
            pub.get_subscription_count() > 0 for pub in pubs.values()), "the cascade",
            spin_s=0.02)
        q = cv.pitch_yaw_to_quat(math.radians(2.0), 0.0)

        def sample(k, motor_cmd):
            s = k * T_NS
            pubs["clock"].publish(cv.clock_to_msg(s))
            if k > 0:  # the mixer's command of the previous sample
                pubs["device_motor_cmd"].publish(cv.motor_cmd_to_msg(s - T_NS, *motor_cmd))
            p.spin(0.005)
            pubs["imu"].publish(cv.imu_to_msg(s, q, (0.0, 0.0, 0.0)))
            pubs["joint_states"].publish(cv.joints_to_msg("joint_states", s, position=(0, 0),
                                                          velocity=(0, 0)))
            pubs["intent"].publish(cv.intent_to_msg(cv.IntentSample(s, 0.0, 0.0, 0.0)))
            p.until(lambda: s in volts, f"/balance/voltage of sample {k}", spin_s=0.02)
            return volts[s]

        gated = [sample(k, (0.0, 0.0)) for k in range(100)]  # 2.5 s at 0 V (not armed)
        # the same robot, with the command applied: winds up (the plant is held still)
        applied = [sample(k, (0.5 * volts[(k - 1) * T_NS],) * 2) for k in range(100, 200)]
        p.until(lambda: int(p.status("cascade").get("loops.held", -1)) >= 99,
                "the held samples on /diagnostics", spin_s=0.02)
    out = p.output
    # held: every gated sample (but the first, before any command) is the start state's output
    assert len(set(gated[2:])) == 1 and abs(gated[-1]) < 2.0, (gated[:5], gated[-5:], out)
    # applied, the same error winds up (4.49 V after 2.5 s measured, towards the 5 V limit)
    assert abs(applied[-1]) > 4.0 and abs(applied[-1]) > abs(gated[-1]) + 2.0, applied[-5:]
    # samples 1-99 held (each sees the previous sample's 0 V command; sample 0 saw none, 100
    # sees sample 99's applied one), none after
    assert int(p.status("cascade")["loops.held"]) == 99, p.status("cascade")
