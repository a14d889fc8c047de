"""Unit-suffix ranges (twip_msgs_py.units): the longest suffix wins, so the nodes and
`twip sim --set` give a rad/s weight its own range and not that of seconds."""
from twip_msgs_py.units import out_of_range, range_for


def test_longest_suffix_wins():
    assert range_for("design.balance.weight_pole_rad_s") == (-1e6, 1e6)
    assert range_for("force_timeout_s") == (0.0, 60.0)
    assert range_for("walk_speed_limit_mps") == (0.0, 10.0)
    assert range_for("stop_decel_mps2") == (0.0, 100.0)
    assert range_for("kp") == (None, None)


def test_out_of_range_names_key_value_and_range():
    assert out_of_range("design.balance.weight_pole_rad_s", -0.1) is None
    assert out_of_range("mixer.motor_voltage_limit_v", 5.0) is None
    assert out_of_range("x.kp", -5.0) is None and out_of_range("x_s", True) is None
    msg = out_of_range("mixer.motor_voltage_limit_v", 1e9)
    assert msg == "mixer.motor_voltage_limit_v=1000000000.0 is outside the range [0.0, 48.0] " \
                  "of its unit"
    assert "outside" in out_of_range("x_timeout_s", float("nan"))
