"""Parameter ranges (twip_msgs_py.units): the longest suffix wins, so the nodes and
`twip sim --set` give a rad/s weight its own range and not that of seconds; a name in the table
gets what its core accepts (open bounds, signed angles, per-node keys)."""
import pytest

from twip_msgs_py.units import POSITIVE, below, interval, out_of_range, range_for


def test_longest_suffix_wins():
    assert range_for("design.balance.weight_pole_rad_s") == (-1e6, 1e6)
    assert range_for("x_timeout_s") == (0.0, 60.0)
    assert range_for("x_speed_limit_mps") == (0.0, 10.0)
    assert range_for("x_decel_mps2") == (0.0, 100.0)
    assert range_for("kp") == (None, None)


def test_angles_are_non_negative_unless_the_table_says_signed():
    assert range_for("imu.angle_noise_deg") == (0.0, 360.0)
    assert range_for("balance_point_deg") == (-below(30.0), below(30.0))
    assert range_for("velocity.initial_psi_ref_deg") == (-90.0, 90.0)
    assert range_for("cascade.velocity.initial_psi_ref_deg") == (-90.0, 90.0)  # a dotted tail


def test_the_table_matches_a_whole_dotted_tail_and_a_node_key_wins():
    assert range_for("motor_voltage_limit_v") == (POSITIVE, 24.0)
    assert range_for("motor_voltage_limit_v", "mixer") == (POSITIVE, 24.0)
    assert range_for("motor_voltage_limit_v", "plant_sim") == (0.0, 24.0)
    assert range_for("plant_sim.motor_voltage_limit_v") == (0.0, 24.0)
    assert range_for("xaw_q") == (None, None)  # not a dotted tail of aw_q
    assert range_for("design.paper_outer_loops.velocity.kp") == (POSITIVE, None)


@pytest.mark.parametrize("lo,hi,text", [
    (0.0, 48.0, "[0.0, 48.0]"), (POSITIVE, 48.0, "(0.0, 48.0]"), (0.0, below(90.0), "[0.0, 90.0)"),
    (1.0, None, "[1.0, inf)"), (None, 2.0, "(-inf, 2.0]")])
def test_interval_says_open_bounds(lo, hi, text):
    assert interval(lo, hi) == text


@pytest.mark.parametrize("key", ["mixer.motor_voltage_limit_v", "cascade.balance.voltage_limit_v",
                                 "steering.voltage_limit_v", "plant_sim.motor_voltage_limit_v"])
def test_a_voltage_limit_cannot_exceed_what_the_voltage_messages_carry(key):
    # a 30 V limit was accepted (range up to 48 V) while every V_psi / motor message above
    # 24 V is refused: the saturated samples' commands were lost
    from twip_msgs_py import convert as cv
    assert range_for(key)[1] == cv.MAX_VOLTAGE
    assert out_of_range(key, 30.0) and out_of_range(key, cv.MAX_VOLTAGE) is None
    cv.voltage_to_msg("balance_voltage", 0, cv.MAX_VOLTAGE)  # the largest allowed limit is carried


def test_out_of_range_names_key_value_and_range():
    assert out_of_range("design.balance.weight_pole_rad_s", -0.1) is None
    assert out_of_range("mixer.motor_voltage_limit_v", 5.0) is None
    assert out_of_range("x.kp", -5.0) is None and out_of_range("x_s", True) is None
    assert out_of_range("x_timeout_s", 61.0) == (
        "x_timeout_s=61.0 is outside the range [0.0, 60.0] of its unit")
    assert out_of_range("mixer.motor_voltage_limit_v", 0.0) == (
        "mixer.motor_voltage_limit_v=0.0 is outside the range (0.0, 24.0] of this key")
    assert out_of_range("safety.supervisor.fall_angle_deg", 300.0)
    assert out_of_range("safety.supervisor.engage_samples", 0)  # integers too
    assert "outside" in out_of_range("x_timeout_s", float("nan"))
