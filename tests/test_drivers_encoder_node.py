"""encoder_driver (in process, its reading handler): wheel rates span the readings it refused
(not the stamps' distance: clock stamps of a real MCU can skip a period), stamps not newer than
the last accepted one refused, a long gap re-anchored without a rate."""
import math

import pytest

from inprocess_node import node_capturing
from twip_msgs_py import contract
from twip_msgs_py import convert as cv

SCALE = 2 * math.pi / 4096  # config/control.yaml counts_per_rev


@pytest.fixture
def drv():
    from twip_drivers.nodes.encoder_driver import EncoderDriver
    with node_capturing(EncoderDriver, lambda m: cv.joints_from_msg(
            m, "joint_states", require=("position", "velocity"))) as node:
        yield node


def _feed(node, k, counts):
    node.on_reading(cv.JointSample(k * node.period_ns, contract.WHEEL_JOINTS,
                                   (float(counts[0]), float(counts[1])), (), ()))


def test_rates_span_refused_readings_and_stale_stamps_are_refused(drv):
    w = 15 * SCALE / drv.dt  # 15 counts per period on the left, -10 on the right
    rate = (w, -w * 10 / 15)
    _feed(drv, 0, (100, 200))
    _feed(drv, 1, (115, 190))
    assert drv.out[-1].velocity == pytest.approx(rate)
    # a period without a frame (a slow MCU crystal under stamp_source: clock): the counts
    # moved one MCU period, so the rate is one period's, not half of it
    _feed(drv, 3, (130, 180))
    assert drv.out[-1].velocity == pytest.approx(rate)
    _feed(drv, 4, (160, 160))  # a reading lost on the way is not seen: 2x for this sample
    assert drv.out[-1].velocity == pytest.approx((2 * w, -2 * w * 10 / 15))
    _feed(drv, 5, (175, 150))
    _feed(drv, 6, (4096 + 3, 4096 + 3))  # a glitch: two impossible counts, refused
    _feed(drv, 7, (4096 + 3, 4096 + 3))
    _feed(drv, 8, (220, 120))
    assert drv.out[-1].velocity == pytest.approx(rate)  # over 3 periods, not 3x
    assert drv.counts["device_encoders.rejected"] == 2
    n = len(drv.out)
    _feed(drv, 8, (235, 110))  # a repeat of the last accepted stamp, then an older one
    _feed(drv, 7, (235, 110))
    assert len(drv.out) == n and drv.counts["device_encoders.stamp_not_newer"] == 2
    assert drv.counts["device_encoders.rejected"] == 4
    assert "is not newer than the last accepted 0.200000 s" in drv.last_error
    _feed(drv, 9, (235, 110))  # the repeats refused by stamp are not samples: one period
    assert drv.out[-1].stamp_ns == 9 * drv.period_ns
    assert drv.out[-1].velocity == pytest.approx(rate)
    _feed(drv, 15, (1000, 100))  # 6 periods > 4: re-anchored, not published
    assert len(drv.out) == n + 1 and drv.counts["encoder.reanchored"] == 1
    _feed(drv, 16, (1015, 90))
    assert drv.out[-1].velocity == pytest.approx(rate)
    assert drv.out[-1].position[0] == pytest.approx(1015 * SCALE)


def test_with_mcu_time_stamps_the_rate_spans_the_stamps_distance(drv):
    # rate_from_stamps (mcu_bridge stamp_source mcu_time): three frames lost on the link made
    # the next rate 4x; the stamps are the MCU's sample times, so their distance is the span
    w = 15 * SCALE / drv.dt
    drv.p["rate_from_stamps"] = True
    _feed(drv, 0, (100, 200))
    _feed(drv, 1, (115, 215))
    _feed(drv, 5, (175, 275))  # samples 2-4 lost: 60 counts over 4 periods
    assert drv.out[-1].velocity == pytest.approx((w, w))
    drv.p["rate_from_stamps"] = False
    _feed(drv, 7, (205, 305))  # the default (stamp_source clock): one period, 2x here
    assert drv.out[-1].velocity == pytest.approx((2 * w, 2 * w))


def test_a_message_the_contract_refuses_counts_among_the_spanned_readings(drv):
    # a NaN count is refused by the contract's check before the handler: the next rate was 2x
    from sensor_msgs.msg import JointState
    w = 15 * SCALE / drv.dt
    _feed(drv, 0, (100, 200))
    _feed(drv, 1, (115, 215))
    bad = cv.joints_to_msg("device_encoders", 2 * drv.period_ns, position=(130.0, 230.0))
    bad.position = [float("nan"), 230.0]
    assert isinstance(bad, JointState)
    with pytest.raises(Exception):
        drv._parse(bad)
    _feed(drv, 3, (145, 245))
    assert drv.out[-1].velocity == pytest.approx((w, w))  # over 2 periods, not 2x
    # and a re-anchor WARNs on /diagnostics
    from diagnostic_msgs.msg import DiagnosticStatus
    _feed(drv, 10, (500, 500))
    assert drv.diagnostics_level()[0] == DiagnosticStatus.WARN


def test_a_refused_reading_is_logged_with_its_reason_and_warns_in_diagnostics(drv, capfd):
    from diagnostic_msgs.msg import DiagnosticStatus
    _feed(drv, 0, (100, 200))
    assert drv.diagnostics_level()[0] == DiagnosticStatus.OK
    _feed(drv, 1, (4096 + 3, 200))  # outside the encoder's range: refused by the core
    err = capfd.readouterr().err
    line = [ln for ln in err.splitlines() if "rejected:" in ln]
    assert len(line) == 1 and drv.last_error in line[0], err
    assert "4099" in drv.last_error, drv.last_error  # the offending count is named
    assert drv.diagnostics_level() == (DiagnosticStatus.WARN, drv.last_error)


def test_refusals_are_logged_per_counter_warn_whatever_their_name_and_report_at_once(drv,
                                                                                     capfd):
    """node_tools.ShellNode.reject: rclpy throttled the log line per call site, so one topic
    refusing steadily hid every other's reason; only ``.rejected`` counters made /diagnostics
    WARN; a node whose every input is refused published no report (its last one said OK)."""
    from diagnostic_msgs.msg import DiagnosticStatus
    sent = []
    publish = drv.publish_diagnostics
    drv.publish_diagnostics = lambda stamp_ns=None: sent.append(drv.diagnostics_level()) or \
        publish(stamp_ns)
    capfd.readouterr()
    assert drv.diagnostics_level()[0] == DiagnosticStatus.OK
    drv.reject("device_motor_cmd.late", "reason B")  # a counter not named .rejected
    assert drv.diagnostics_level() == (DiagnosticStatus.WARN, "reason B")
    assert sent == [(DiagnosticStatus.WARN, "reason B")]  # reported with the first refusal
    for _ in range(3):
        drv.reject("imu.rejected", "reason A")
    err = capfd.readouterr().err
    assert err.count("rejected: reason A") == 1 and err.count("rejected: reason B") == 1, err
    assert len(sent) == 1  # at most one report per diagnostics period


def test_use_sim_time_cannot_be_switched_on_a_running_node(drv):
    # every ShellNode picks /clock or wall timers at start-up; rclpy would switch the clock
    from rclpy.parameter import Parameter
    same = drv.get_parameter("use_sim_time").value
    r = drv.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, not same)])[0]
    assert not r.successful and "read at start-up only" in r.reason, r.reason
    assert drv.get_parameter("use_sim_time").value == same
    assert drv.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, same)])[0].successful
