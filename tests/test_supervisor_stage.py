"""The composed safety stage: grip -> supervisor -> walk limits, one control period at a time."""
import math

import pytest

from twip_control.safety import ParamError, State
from twip_control.safety.stage import SafetyStage

T = 0.025
PARAMS = {
    "supervisor": {"fall_angle_deg": 25.0, "engage_samples": 3},
    "grip": {"on_threshold": 3.0, "off_threshold": 1.5},
    "walk_limits": {"v_max_forward": 0.5, "v_max_backward": 0.2, "accel_max": 0.5,
                    "decel_max": 1.0, "yaw_rate_max": 0.5, "yaw_accel_max": 2.0},
}


class Run:
    def __init__(self):
        self.stage = SafetyStage.from_params(PARAMS, control_period=T)
        self.k = 0

    def step(self, f=(0.0, 0.0), v=0.0, w=0.0, stale=(), pitch=0.0, **kw):
        t = self.k * T
        stamps = {name: (t - 1.0 if name in stale else t) for name in ("imu", "enc", "force")}
        d = self.stage.step(t, pitch, stamps["imu"], stamps["enc"], stamps["force"], f[0], f[1],
                            v, w, **kw)
        self.k += 1
        return d


def test_push_walks_with_limited_acceleration_and_letting_go_stops_at_the_decel_limit():
    r = Run()
    r.step(arm_request=True)
    for _ in range(3):
        d = r.step()
    assert d.out.state is State.BALANCING and d.v_ff == 0.0
    vs = []
    for _ in range(60):  # 1.5 s pushing for 0.8 m/s: limited to 0.5 m/s at 0.5 m/s^2
        d = r.step(f=(10.0, 10.0), v=0.8)
        vs.append(d.v_ff)
    assert d.out.state is State.WALKING
    assert max(b - a for a, b in zip(vs, vs[1:])) <= 0.5 * T + 1e-12
    assert vs[-1] == pytest.approx(min(0.5, 0.5 * T * 58), abs=1e-9)  # 2 confirmation samples
    v_let_go = vs[-1]
    trace = [r.step(v=0.0).v_ff for _ in range(60)]  # hands off
    assert r.stage.supervisor.state is State.HOLDING
    assert all(b <= a for a, b in zip(trace, trace[1:]))
    assert max(a - b for a, b in zip([v_let_go] + trace, trace)) <= 1.0 * T + 1e-12
    assert trace[-1] == 0.0


def test_an_estop_ramps_down_from_the_command_followed_in_balancing_too():
    """Grips at 2.7 N: above the intent's 2 N (the robot walks slowly) but below the grip
    detector's 3 N (the supervisor stays in balancing). The loops follow the intent there, so
    the limiter does too, and an e-stop ramps down from that command at decel_max instead of
    stepping it to 0 (the hold point jumped 0.14 m in one sample when it tracked 0)."""
    r = Run()
    r.step(arm_request=True)
    for _ in range(3):
        r.step()
    vs = [r.step(f=(2.7, 2.7), v=0.15).v_ff for _ in range(20)]
    assert r.stage.supervisor.state is State.BALANCING
    assert vs[-1] == pytest.approx(0.15)  # 0.5 m/s^2: 0.15 m/s after 12 samples
    stop = [r.step(f=(2.7, 2.7), v=0.15, estop=True) for _ in range(8)]
    assert all(d.out.state is State.PROTECTIVE_STOP for d in stop)
    assert [d.v_ff for d in stop] == [pytest.approx(max(0.0, 0.15 - (i + 1) * 1.0 * T))
                                      for i in range(8)]


def test_stale_encoders_void_the_walk_command_and_stale_imu_cuts_the_motors():
    r = Run()
    r.step(arm_request=True)
    for _ in range(3):
        r.step()
    for _ in range(10):
        r.step(f=(10.0, 10.0), v=0.3)
    d = r.step(f=(10.0, 10.0), v=0.3, stale=("enc",))
    assert d.out.state is State.PROTECTIVE_STOP and d.out.motors_enabled
    assert not d.out.outer_loops_enabled and d.v_ff == 0.0
    d = r.step(stale=("imu",))
    assert not d.out.motors_enabled and d.ages[0] == pytest.approx(1.0)


def test_missing_samples_count_as_infinitely_old():
    stage = SafetyStage.from_params(PARAMS, control_period=T)
    d = stage.step(0.0, None, None, None, None, 0.0, 0.0, 0.0, 0.0, arm_request=True)
    assert d.out.state is State.IDLE and "IMU" in d.out.refused
    assert all(math.isinf(a) for a in d.ages)


@pytest.mark.parametrize("params,key", [
    ({**PARAMS, "extra": {}}, "safety.extra"),
    ({k: v for k, v in PARAMS.items() if k != "grip"}, "safety.grip"),
    ({**PARAMS, "supervisor": {"control_period": 0.01}}, "control_period"),
    ({**PARAMS, "supervisor": {"fall_angle_deg": -1}}, "fall_angle_deg"),
    ({**PARAMS, "walk_limits": {**PARAMS["walk_limits"], "accel_max": 0}}, "accel_max")])
def test_config_errors_name_the_key(params, key):
    with pytest.raises(ParamError, match=key):
        SafetyStage.from_params(params, control_period=T)


def test_supervisor_walk_limits_must_cover_the_intents():
    from twip_control.cores.config import load_control_config
    from twip_control.safety.limits import WalkLimitParams
    from twip_control.safety.params import ParamError
    from twip_control.safety.stage import check_walk_limits_cover_intent
    intent = load_control_config()["handrail_intent"]["intent"]
    ok = dict(v_max_forward=0.5, v_max_backward=0.2, accel_max=0.5, decel_max=0.8,
              yaw_rate_max=1.0472, yaw_accel_max=3.1416)
    check_walk_limits_cover_intent(WalkLimitParams(**ok), intent)  # the shipped values
    with pytest.raises(ParamError, match="v_max_forward=0.4 .*walk_speed_limit_mps"):
        check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "v_max_forward": 0.4}), intent)
    with pytest.raises(ParamError, match="yaw_rate_max=0.5 .*max_turn_rate_dps"):
        check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "yaw_rate_max": 0.5}), intent)
    # the go-to planner turns at up to 60 deg/s: a 30 deg/s limit would clip its stop ramp
    with pytest.raises(ParamError, match=r"yaw_rate_max=0.5236 .*goto.max_turn_rate_dps"):
        check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "yaw_rate_max": 0.5236}),
                                       intent)
    with pytest.raises(ParamError, match="v_max_backward=0.1 .*walk_backward_limit_mps"):
        check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "v_max_backward": 0.1}), intent)
    # go-to backs up to a goal it passed at up to its speed: 0.3 m/s against 0.2 backwards
    fast = {**intent, "goto": {**intent["goto"], "max_speed_mps": 0.3}}
    with pytest.raises(ParamError, match=r"v_max_backward=0.2 .*goto.max_speed_mps"):
        check_walk_limits_cover_intent(WalkLimitParams(**ok), fast)
    assert intent["walk_decel_mps2"] == 0.8  # config/control.yaml
    with pytest.raises(ParamError, match=r"decel_max=0.5 .*walk_decel_mps2 \(0.8 in SI"):
        check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "decel_max": 0.5}), intent)
    # the slews: a limiter slower than the command lags it (the go-to planner turns at up to
    # 180 deg/s^2; 1.5 rad/s^2 was shipped), and a stop starts from that lagging copy
    with pytest.raises(ParamError, match=r"yaw_accel_max=1.5 .*turn_accel_dps2 \(1.50098"):
        check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "yaw_accel_max": 1.5}), intent)
    with pytest.raises(ParamError, match=r"yaw_accel_max=2.0 .*goto.max_turn_accel_dps2"):
        check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "yaw_accel_max": 2.0}), intent)
    with pytest.raises(ParamError, match=r"yaw_accel_max=1.0 .*turn_accel_dps2"):
        check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "yaw_accel_max": 1.0}), intent)
    with pytest.raises(ParamError, match=r"accel_max=0.3 .*walk_accel_mps2"):
        check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "accel_max": 0.3}), intent)
    # equal limits are enough; only a tighter supervisor limit is refused
    check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "decel_max": 0.8}), intent)
    check_walk_limits_cover_intent(WalkLimitParams(**{**ok, "decel_max": 1.2}), intent)


def test_with_the_shipped_limits_the_limiter_follows_a_go_to_turn_exactly():
    """A go-to turn (the intent core's own planner, config/control.yaml) through the shipped
    config/safety.yaml: the limiter's copy, from which an e-stop ramps down, is the command
    itself. With yaw_accel_max 1.5 rad/s^2 it lagged the planner's 180 deg/s^2 turn by up to
    33 deg/s, and an e-stop then stepped the yaw-rate command (54 -> 21.5 deg/s)."""
    from collections import namedtuple

    from twip_control.cores.config import load_control_config
    from twip_control.cores.intent import IntentCore
    from twip_control.nodes.supervisor import safety_config
    stage = SafetyStage.from_params(safety_config()["safety"], control_period=T)
    intent = IntentCore.from_params(load_control_config()["handrail_intent"]["intent"], dt=T)
    Pose = namedtuple("Pose", "x y yaw")
    x, yaw, gaps, rates = 0.5, 0.0, [], []
    for k in range(200):
        if k == 10:  # balancing by now: a goal behind the robot, a turn at the full slew
            assert stage.supervisor.state is State.BALANCING
            intent.set_goal(-2.0, 0.0, 0.0)
        cmd = intent.step(0.0, 0.0, Pose(x, 0.0, yaw))
        d = stage.step(k * T, 0.0, k * T, k * T, k * T, 0.0, 0.0, cmd.v_ff, cmd.yaw_rate_ff,
                       arm_request=(k == 0))
        if d.out.motors_enabled:
            gaps.append(abs(d.yaw_rate_ff - cmd.yaw_rate_ff))
            rates.append(abs(cmd.yaw_rate_ff))
        yaw += cmd.yaw_rate_ff * T
        x += cmd.v_ff * T * math.cos(yaw)
    assert max(rates) > math.radians(50)  # it did turn at the planner's rate
    assert max(gaps) < 1e-9, math.degrees(max(gaps))
