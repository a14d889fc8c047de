"""Mixer, intent, velocity/position/steering loops, go-to planner, config validation."""
import math

import numpy as np
import pytest

from twip_control.cores import config as CC
from twip_control.cores._util import ParamError
from twip_control.cores.goto import GotoPlanner
from twip_control.cores.intent import IntentCore, handrail_force_torque
from twip_control.cores.mixer import Mixer
from twip_control.cores.position import PositionLoop
from twip_control.cores.velocity import VelocityLoop


def test_mixer_eq_23_26_and_pitch_priority():
    m = Mixer(5.0)
    o = m.step(2.0, 1.0)
    assert (o.v_left, o.v_right) == (1.5, 0.5)  # V_l = .5 V_psi + .5 V_phi, V_r = .5 - .5
    o = m.step(8.0, 6.0)  # steering gets only the headroom left by the pitch channel
    assert o.v_psi == 8.0 and o.v_phi == 2.0
    assert max(abs(o.v_left), abs(o.v_right)) <= 5.0 + 1e-12
    o = m.step(-12.0, 3.0)  # pitch alone beyond both motors: clipped, no steering
    assert o.v_psi == -10.0 and o.v_phi == 0.0 and o.v_left == o.v_right == -5.0
    b = m.step(np.array([2.0, 8.0]), np.array([1.0, 6.0]))
    assert b.v_left.tolist() == [1.5, 5.0] and b.v_right.tolist() == [0.5, 3.0]


def test_intent_eq_32_33():
    assert handrail_force_torque(7.5, 7.5, 2.0, 0.2) == (15.0, 0.0)
    f, t = handrail_force_torque(3.0, 0.5, 2.0, 0.2)  # F_r < 2 N: no forward force
    assert f == 0.0 and t == pytest.approx(-0.5)


def test_intent_mapping_meets_the_papers_stated_behaviour():
    it = CC.build_intent(CC.load_control_config())

    def hold(f_l, f_r, seconds=2.0):  # the commands once their slew limits have settled
        for _ in range(int(seconds / 0.025)):
            c = it.step(f_l, f_r)
        return c
    c = hold(7.5, 7.5)
    assert c.v_ff == pytest.approx(0.4) and c.yaw_rate_ff == 0.0  # 15 N -> 0.4 m/s
    c = hold(3.0, 0.5)  # -0.5 N m below the force threshold: turn right on the spot
    assert c.v_ff == 0.0 and math.degrees(c.yaw_rate_ff) == pytest.approx(-15.0)
    c = hold(40.0, 40.0)
    assert c.v_ff == 0.5  # walk speed limit
    c = hold(1.0, 1.0)
    assert c == (0.0, 0.0, 0.0, 0.0)  # below threshold, |T| in the dead band
    c = hold(-20.0, -20.0)  # pulling the handrail: walking backwards, at most 0.2 m/s
    back = CC.load_control_config()["handrail_intent"]["intent"]["walk_backward_limit_mps"]
    assert back == 0.2 and c.v_ff == -back
    batch = CC.build_intent(CC.load_control_config())
    for _ in range(80):
        cb = batch.step(np.array([-20.0, 20.0]), np.array([-20.0, 20.0]))
    assert cb.v_ff.tolist() == [-back, 0.5]


def test_intent_walk_commands_are_slew_limited_both_ways():
    cfg = CC.load_control_config()["handrail_intent"]["intent"]
    it = CC.build_intent(CC.load_control_config())
    dt = 0.025
    v = [it.step(40.0, 40.0).v_ff for _ in range(8)]  # a shove: 0.5 m/s asked at once
    assert np.diff([0.0] + v) == pytest.approx(cfg["walk_accel_mps2"] * dt)
    while it.step(40.0, 40.0).v_ff < 0.5:
        pass
    v = [it.step(0.0, 0.0).v_ff for _ in range(4)]  # let go: slows at the decel limit
    assert np.diff([0.5] + v) == pytest.approx(-cfg["walk_decel_mps2"] * dt)
    r = it.step(0.0, 0.0).yaw_rate_ff
    r2 = it.step(3.0, 0.5).yaw_rate_ff  # a twist: the yaw rate ramps too
    assert r == 0.0 and r2 == pytest.approx(-math.radians(cfg["turn_accel_dps2"]) * dt)
    batch = CC.build_intent(CC.load_control_config())  # the batch path agrees
    vb = [batch.step(np.full(3, 40.0), np.full(3, 40.0)).v_ff for _ in range(3)]
    assert np.allclose(vb[-1], 3 * cfg["walk_accel_mps2"] * dt)


def test_a_reversed_walk_command_first_comes_to_zero():
    """Push then pull: the command slows to 0 at the decel limit and only then grows the
    other way at the accel limit (stepping across zero at the decel limit let |v_ff| grow by
    0.015 m/s in one sample, 0.6 m/s^2 against walk_accel_mps2 0.5: a reviewer's case)."""
    cfg = CC.load_control_config()["handrail_intent"]["intent"]
    dt, up, down = 0.025, cfg["walk_accel_mps2"], cfg["walk_decel_mps2"]
    for batch in (False, True):
        it = CC.build_intent(CC.load_control_config())
        f = (lambda x: np.full(2, x)) if batch else float
        v = [float(np.max(it.step(f(5.0), f(5.0)).v_ff)) for _ in range(5)]
        v += [float(np.max(it.step(f(-5.0), f(-5.0)).v_ff)) for _ in range(20)]
        d = np.diff([0.0] + v)
        grows = np.abs(v) > np.abs([0.0] + v[:-1])
        assert np.all(np.abs(d[grows]) <= up * dt * (1 + 1e-9)), d
        assert np.all(np.abs(d) <= down * dt * (1 + 1e-9)), d
        assert 0.0 in v and min(v) < -0.05  # it passes through zero, then walks backwards


def test_velocity_loop_limit_and_back_calculation():
    v = VelocityLoop(0.0335, 0.0335, 0.025, math.radians(3.0), 1.0)
    for _ in range(4000):  # 100 s of a large speed error: saturated at 3 deg
        out = v.step(1.0, 0.0)
    assert out == pytest.approx(math.radians(3.0))
    assert v.integ < 0.2  # anti-windup: the integrator tracks the limit, not 3.35 rad
    for _ in range(40):
        out = v.step(0.0, 0.0)
    assert out < math.radians(3.0)  # leaves the limit at once when the error goes away


def test_velocity_loop_back_calculation_fixed_point_and_speed_filter():
    # kp = 0.16, ki = 0.1, T_t = 0.15 s (config/control.yaml; T_t != kp/ki = 1.6 s). While a
    # sustained error e saturates psi_ref at the limit, back-calculation stops the integrator
    # where its input vanishes: ki e + (lim - (kp e + I)) / T_t = 0, i.e.
    # I* = lim + T_t ki e - kp e (here below 0: the lean the loop unlearns)
    kp, ki, tt, dt, lim, e = 0.16, 0.1, 0.15, 0.025, math.radians(3.0), 0.5
    fixed = lim + tt * ki * e - kp * e
    assert kp * e + fixed > lim  # still saturated at the fixed point
    v = VelocityLoop(kp, ki, dt, lim, tt)
    for _ in range(400):  # 10 s; the integrator contracts by 1 - dt/T_t = 5/6 per sample
        out = v.step(e, 0.0)
        assert out == lim
    assert v.integ == pytest.approx(fixed, abs=1e-12)
    # the error goes away: psi_ref = kp 0 + I*, strictly inside the limit at once, and stays
    out = v.step(0.0, 0.0)
    assert out == pytest.approx(fixed, abs=1e-12) and -lim < out < lim
    assert v.step(0.0, 0.0) == pytest.approx(fixed, abs=1e-12)
    # the speed low-pass (speed_filter_tc_s = 0.2 s): first sample taken as is, then
    # v_f += alpha (v - v_f), alpha = dt / (tc + dt) = 1/9; with ki = 0, psi_ref = -kp v_f
    tc = 0.2
    alpha = dt / (tc + dt)
    assert alpha == pytest.approx(1.0 / 9.0)
    f = VelocityLoop(kp, 0.0, dt, 1.0, tt, speed_filter_tc_s=tc)
    speeds = [0.2] + [0.0] * 10 + [0.5] * 10
    want, vf = [], None
    for k, sp in enumerate(speeds):
        vf = sp if k == 0 else vf + alpha * (sp - vf)
        want.append(-kp * vf)
    got = [f.step(0.0, sp) for sp in speeds]
    assert got[0] == pytest.approx(-kp * 0.2, abs=1e-15)
    assert got[1:11] == [pytest.approx(-kp * 0.2 * (8.0 / 9.0) ** k, abs=1e-15)
                         for k in range(1, 11)]
    assert got == [pytest.approx(w, abs=1e-15) for w in want]
    assert VelocityLoop(kp, 0.0, dt, 1.0, tt).step(0.0, 0.3) == pytest.approx(-kp * 0.3)  # 0: off


def test_velocity_loop_hold_keeps_psi_ref_and_the_integrator():
    kp, ki, dt, lim, tt = 0.16, 0.1, 0.025, math.radians(3.0), 0.15
    v = VelocityLoop(kp, ki, dt, lim, tt)
    for _ in range(3):
        out = v.step(0.2, 0.0)
    # psi_ref = kp e + I (I before this sample's update); I grows by dt ki e per sample
    assert out == pytest.approx(kp * 0.2 + 2 * dt * ki * 0.2, abs=1e-15)
    assert v.integ == pytest.approx(3 * dt * ki * 0.2, abs=1e-15)
    held_ref, held_i = v.psi_ref, v.integ
    for v_ref, speed in ((-0.3, 0.1), (1.0, -1.0), (0.0, 0.0)):  # very different errors
        assert v.step(v_ref, speed, hold=True) == held_ref
        assert v.psi_ref == held_ref and v.integ == held_i
    out = v.step(0.2, 0.0)  # released: goes on from the held integrator
    assert out == pytest.approx(kp * 0.2 + held_i, abs=1e-15)
    assert v.integ == pytest.approx(held_i + dt * ki * 0.2, abs=1e-15)
    # batch: a mask holds only its plants
    vb = VelocityLoop(kp, ki, dt, lim, tt, batch=2)
    vb.step(np.array([0.2, 0.2]), np.zeros(2))
    r0, i0 = vb.psi_ref.copy(), vb.integ.copy()
    out = vb.step(np.array([-0.2, -0.2]), np.zeros(2), hold=np.array([True, False]))
    assert out[0] == r0[0] and vb.integ[0] == i0[0]
    assert out[1] == pytest.approx(kp * -0.2 + i0[1], abs=1e-15)  # inside the limit
    assert vb.integ[1] == pytest.approx(i0[1] + dt * ki * -0.2, abs=1e-15)


def test_velocity_loop_integrates_to_the_balance_point():
    v = VelocityLoop(0.0335, 0.0335, 0.025, math.radians(3.0), 1.0)
    # a plant whose speed grows with (psi_ref - 1 deg): v' = 5 (psi_ref - bp)
    speed, bp = 0.0, math.radians(1.0)
    for _ in range(3000):
        psi_ref = v.step(0.0, speed)
        speed += 0.025 * 5.0 * (psi_ref - bp)
    assert math.degrees(psi_ref) == pytest.approx(1.0, abs=0.02)


def test_position_loop_hold_feedforward_and_walk_clamp():
    p = PositionLoop(0.09, 0.025, 0.3, 0.5, 0.1)
    assert p.step(0.0) == 0.0 and p.p_ref == 0.0
    assert p.step(-1.0) == pytest.approx(0.09)  # hold: V_ref = C_p (p_ref - p)
    assert p.step(-10.0) == 0.3  # |V_ref| <= 0.3 m/s (Section 4.2)
    w = PositionLoop(0.09, 0.025, 0.3, 0.5, 0.1)
    w.step(0.0)
    for k in range(40):
        vr = w.step(0.4 * 0.025 * (k + 1), v_ff=0.4)  # robot follows exactly
    assert vr == pytest.approx(0.4)
    for _ in range(100):
        vr = w.step(0.0, v_ff=0.4)  # robot stuck: hold point clamps at 0.1 m ahead
    assert w.p_ref == pytest.approx(0.1) and vr == 0.4 + 0.09 * 0.1


def test_walking_backwards_the_position_loop_never_asks_for_more_than_the_backward_limit():
    # cores/position.py: pulling the handrail brings the robot towards the walker; a robot that
    # lags the hold point must not catch up faster than walk_backward_limit_mps (0.2 m/s), while
    # forwards the walk limit (0.5 m/s) and when holding the paper's 0.3 m/s still apply
    pl = PositionLoop(0.5, 0.025, 0.3, 0.5, 0.1, walk_backward_limit_mps=0.2)
    pl.step(0.0)
    refs = [pl.step(0.0, v_ff=-0.2) for _ in range(100)]  # robot stuck: hold point 0.1 m behind
    assert pl.p_ref == pytest.approx(-0.1)
    assert min(refs) == -0.2  # -0.2 + 0.5 x -0.1 = -0.25 before
    # without it the limit is symmetric: -0.2 + 0.5 (-0.2 x 0.025) on the first step
    assert PositionLoop(0.5, 0.025, 0.3, 0.5, 0.1).step(0.0, v_ff=-0.2) == pytest.approx(-0.2025)
    fw = PositionLoop(2.0, 0.025, 0.3, 0.5, 0.1, walk_backward_limit_mps=0.2)
    fw.step(0.0)
    assert [fw.step(0.0, v_ff=0.45) for _ in range(100)][-1] == 0.5
    hold = PositionLoop(2.0, 0.025, 0.3, 0.5, 0.1, walk_backward_limit_mps=0.2)
    hold.step(0.0)
    assert hold.step(1.0) == -0.3  # holding: the paper's symmetric 0.3 m/s
    # the batch form gives each plant the same
    pb = PositionLoop(0.5, 0.025, 0.3, 0.5, 0.1, batch=3, walk_backward_limit_mps=0.2)
    pb.step(np.zeros(3))
    for _ in range(100):
        u = pb.step(np.zeros(3), v_ff=np.array([-0.2, 0.4, 0.0]))
    assert u.tolist() == [-0.2, pytest.approx(0.45), 0.0]
    hb = PositionLoop(2.0, 0.025, 0.3, 0.5, 0.1, batch=2, walk_backward_limit_mps=0.2)
    hb.step(np.zeros(2))
    assert hb.step(np.array([1.0, -1.0])).tolist() == [-0.3, 0.3]
    # from config: the key is required and positive
    pos = dict(speed_limit_mps=0.3, walk_speed_limit_mps=0.5, max_walk_error_m=0.1,
               stop_decel_mps2=0.35)
    with pytest.raises(ValueError, match="walk_backward_limit_mps"):
        PositionLoop.from_params(pos, 0.5, 0.025)
    with pytest.raises(ValueError, match="walk_backward_limit_mps"):
        PositionLoop.from_params(dict(pos, walk_backward_limit_mps=0.0), 0.5, 0.025)
    assert PositionLoop.from_params(dict(pos, walk_backward_limit_mps=0.2), 0.5,
                                    0.025).v_walk_back == 0.2


def test_position_loop_moves_the_hold_point_to_where_the_robot_can_stop():
    # cores/position.py: after a walk the hold point moves ahead to p + v |v| / (2 a) while the
    # robot still moves in the walk's direction, never back
    def run(a, steps):
        pl = PositionLoop(0.5, 0.025, 0.3, 0.5, 0.1, stop_decel_mps2=a)
        pl.step(0.0)
        refs = []
        for p, v_ff, v in steps:
            pl.step(p, v_ff=v_ff, v=v)
            refs.append(pl.p_ref)
        return refs
    walk = [(0.01 * (k + 1), 0.4, 0.4) for k in range(40)]  # robot follows exactly
    after = [(0.45, 0.0, 0.3),   # command ends, robot 5 cm on at 0.3 m/s
             (0.50, 0.0, 0.1),   # predicted stop behind the hold point: it stays
             (0.52, 0.0, -0.01),  # moving back: the stop is over
             (0.90, 0.0, 0.5)]   # later motion does not move the hold point
    refs = run(0.35, walk + after)
    assert refs[39] == pytest.approx(0.40)
    assert refs[40] == pytest.approx(0.45 + 0.09 / 0.7)
    assert refs[41] == refs[42] == refs[43] == refs[40]
    assert run(0.0, walk + after)[40:] == [pytest.approx(0.40)] * 4  # 0 = off
    # backwards walk: the mirror image
    back = run(0.35, [(-p, -vf, -v) for p, vf, v in walk + after])
    assert back[40] == pytest.approx(-(0.45 + 0.09 / 0.7))
    # settling onto the hold point without reversing also ends the stop (below STOPPED_MPS):
    # a later push in the walk's direction does not drag the hold point along
    settle = [(0.45, 0.0, 0.3), (0.55, 0.0, 0.01), (0.60, 0.0, 0.2)]
    r = run(0.35, walk + settle)
    assert r[-1] == r[-2] == r[-3]
    # follow_stop False (the supervisor's stop ramp) ends it at once
    pl = PositionLoop(0.5, 0.025, 0.3, 0.5, 0.1, stop_decel_mps2=0.35)
    pl.step(0.0)
    for p_, vf, v_ in walk:
        pl.step(p_, v_ff=vf, v=v_)
    pl.step(0.45, v=0.3, follow_stop=False)
    assert pl.p_ref == pytest.approx(0.40) and pl.stop_dir == 0.0
    # the batch form gives each plant what the scalar form gives it (hold point, V_ref, state)
    seqs = [walk + after, [(-p, -vf, -v) for p, vf, v in walk + after],
            [(0.01 * k, 0.0, 0.2) for k in range(44)], walk + settle + [(0.6, 0.0, 0.0)]]

    def scalar(seq):
        pl = PositionLoop(0.5, 0.025, 0.3, 0.5, 0.1, stop_decel_mps2=0.35)
        pl.step(0.0)
        return [(pl.step(p_, v_ff=vf, v=v_), pl.p_ref, pl.stop_dir) for p_, vf, v_ in seq]
    want = [scalar(q) for q in seqs]
    pb = PositionLoop(0.5, 0.025, 0.3, 0.5, 0.1, batch=4, stop_decel_mps2=0.35)
    pb.step(np.zeros(4))
    for k in range(44):
        p, v_ff, v = (np.array([q[k][j] for q in seqs]) for j in range(3))
        u = pb.step(p, v_ff=v_ff, v=v)
        assert u == pytest.approx([w[k][0] for w in want])
        assert pb.p_ref == pytest.approx([w[k][1] for w in want])
        assert pb.stop_dir.tolist() == [w[k][2] for w in want]


def test_velocity_loop_restores_the_balance_point_when_a_walk_ends():
    # cores/velocity.py: the lean learnt against the walker's push ends with the walk
    for restore in (True, False):
        v = VelocityLoop(0.16, 0.1, 0.025, math.radians(3.0), 0.15,
                         restore_balance_point_after_walk=restore)
        v.integ = 0.017  # learnt at rest
        v.walk_edge(False)
        for _ in range(200):
            v.walk_edge(True)
            v.step(0.4, 0.3)
        learnt = v.integ
        assert abs(learnt - 0.017) > 0.01
        v.walk_edge(False)
        assert v.integ == (0.017 if restore else learnt)
    # the walk ended by the supervisor's stop ramp (the walker may still push): kept
    v = VelocityLoop(0.16, 0.1, 0.025, math.radians(3.0), 0.15,
                     restore_balance_point_after_walk=True)
    v.integ = 0.017
    v.walk_edge(False)
    v.walk_edge(True)
    v.integ = -0.02
    v.walk_edge(False, restore=False)
    assert v.integ == -0.02
    vb = VelocityLoop(0.16, 0.1, 0.025, math.radians(3.0), 0.15, batch=2,
                      restore_balance_point_after_walk=True)
    vb.integ = np.array([0.01, 0.02])
    vb.walk_edge(np.array([False, False]))
    vb.walk_edge(np.array([True, False]))  # only plant 0 walks
    vb.integ = np.array([-0.03, -0.04])
    vb.walk_edge(np.array([False, False]))
    assert vb.integ.tolist() == [0.01, -0.04]


def test_stop_and_restore_parameters_are_checked_by_name():
    for section, key, bad in (("position", "stop_decel_mps2", -0.1),
                              ("velocity", "restore_balance_point_after_walk", "yes")):
        with pytest.raises(ParamError, match=f"{section}.{key}"):
            CC.build_cascade(CC.load_control_config(
                overrides={"cascade": {section: {key: bad}}}))


def test_steering_unwraps_and_integrates_the_rate():
    cfg = CC.load_control_config()
    st = CC.build_steering(cfg)
    st.step(math.pi - 0.01)
    o = st.step(-math.pi + 0.01)  # crossing +-pi is a 0.02 rad step, not -2 pi
    assert o.phi == pytest.approx(math.pi + 0.01)
    ref0 = o.phi_ref
    o = st.step(-math.pi + 0.01, yaw_rate_ff=0.2)
    assert o.phi_ref == pytest.approx(ref0 + 0.2 * 0.025)


def _unicycle(g, goal, pose=(0.0, 0.0, 0.0), steps=4000, dt=0.025):
    """A robot that does what the planner commands, exactly: (phases seen, final pose)."""
    x, y, yaw = pose
    phases = []
    for _ in range(steps):
        c = g.step(x, y, yaw, *goal)
        phases.append(g.phase)
        if g.reached:
            break
        yaw += c.yaw_rate * dt
        x += c.v * dt * math.cos(yaw)
        y += c.v * dt * math.sin(yaw)
    return phases, (x, y, yaw)


def test_goto_planner_turns_first_then_drives():
    g = GotoPlanner(0.5, 3.0, 0.2, 0.1, 60.0, 0.2, 10.0, 1e9, 0.005, dt=0.025)
    c = g.step(0.0, 0.0, 0.0, 1.0, 1.0, math.pi / 4)
    assert c.v == 0.0 and c.yaw_rate > 0  # heading error 45 deg: turn left first
    for _ in range(100):
        c = g.step(0.0, 0.0, math.pi / 4, 1.0, 1.0, math.pi / 4)
    assert c.v == pytest.approx(0.2) and abs(c.yaw_rate) < 1e-9  # slew-limited, saturated
    assert g.phase == "approach"
    c = g.step(1.05, 1.05, math.pi / 4, 1.0, 1.0, math.pi / 4)  # passed it: near, back up
    assert g.phase == "near" and c.v < 0.2
    vs = [0.2, c.v]
    for _ in range(200):  # held there: the speed slews (0.1 m/s^2) to kd * along < 0
        c = g.step(1.05, 1.05, math.pi / 4, 1.0, 1.0, math.pi / 4)
        vs.append(c.v)
    along = -0.05 * math.sqrt(2.0)  # the goal 7 cm behind, along the heading
    assert c.v == pytest.approx(0.5 * along, abs=1e-12) and c.v < 0.0
    assert np.diff(vs)[:90] == pytest.approx(-0.1 * 0.025, abs=1e-12)
    assert c.heading_error == pytest.approx(0.0, abs=1e-12) and c.yaw_rate == pytest.approx(0.0)
    # farther behind (0.42 m, within 3 radii): still backing up, at the speed limit
    for _ in range(200):
        c = g.step(1.3, 1.3, math.pi / 4, 1.0, 1.0, math.pi / 4)
    assert g.phase == "near" and c.v == pytest.approx(-0.2, abs=1e-12)
    c = g.step(0.35, 1.0, math.pi / 4, 1.0, 1.0, math.pi / 4)  # 0.65 m away: start over
    assert g.phase == "approach"
    assert c.heading_error == pytest.approx(-math.pi / 4, abs=1e-12)  # the bearing again
    # a fresh planner more than 3 radii past the goal turns round to it
    g2 = GotoPlanner(0.5, 3.0, 0.2, 0.1, 60.0, 0.2, 10.0, 1e9, 0.005, dt=0.025)
    c = g2.step(1.5, 1.5, math.pi / 4, 1.0, 1.0, math.pi / 4)
    assert g2.phase == "approach" and abs(c.heading_error) == pytest.approx(math.pi, abs=1e-12)
    assert c.v == 0.0


@pytest.mark.parametrize("goal,start", [
    ((1.0, 0.0, math.pi / 2), (0.0, 0.0, 0.0)),     # a final turn: ended 108 mm off before
    ((0.0, 0.15, 0.0), (0.0, 0.0, 0.0)),            # close, sideways: 150 mm off before
    ((-0.5, 0.0, math.pi / 2), (0.0, 0.0, 0.0)),    # behind, within 3 radii: 498 mm off before
    ((-0.3, 0.3, 0.0), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, math.pi), (0.0, 0.0, 0.0)),         # on the spot
    ((2.0, -1.0, -2.5), (0.5, 0.5, 3.0))])
def test_goto_planner_ends_on_the_goal_pose_whatever_the_approach(goal, start):
    # cores/goto.py: approach, near (forwards or backwards), align (turn on the spot to the
    # goal heading); a robot that follows the commands exactly ends on the goal pose
    from twip_control.cores._util import wrap_pi
    g = GotoPlanner(0.5, 3.0, 0.2, 0.1, 60.0, 0.2, 10.0, 180.0, 0.005, dt=0.025)
    phases, (x, y, yaw) = _unicycle(g, goal, start)
    assert g.reached and phases[-1] == "align", phases[-1]
    assert math.hypot(x - goal[0], y - goal[1]) < 0.005
    assert abs(wrap_pi(yaw - goal[2])) < math.radians(0.2)
    assert phases.index("align") > phases.index("near") if "near" in phases else True


def test_goto_planner_turns_to_the_goal_heading_only_after_a_second_within_the_hold_radius():
    g = GotoPlanner(0.5, 3.0, 0.2, 0.1, 60.0, 0.2, 10.0, 180.0, 0.005, dt=0.025)
    goal = (0.0, 0.0, math.pi / 2)
    g.step(0.003, 0.0, 0.0, *goal)  # 3 mm away: near, the heading held
    for _ in range(38):
        c = g.step(0.003, 0.0, 0.0, *goal)
        assert g.phase == "near" and c.yaw_rate == 0.0
    g.step(0.003, 0.0, 0.0, *goal)  # 40 samples: 1 s
    assert g.phase == "align" and g.step(0.003, 0.0, 0.0, *goal).yaw_rate > 0.0
    g.reset()
    for k in range(60):  # swinging through the goal: never 1 s inside, so no turn yet
        g.step(0.02 * math.cos(k * 0.3), 0.0, 0.0, *goal)
    assert g.phase == "near"
    # held 7 mm to the side (the heading latched at 4 mm): no command, and it never aligned
    g.reset()
    g.step(0.004, 0.0, 0.0, *goal)
    for _ in range(41):
        c = g.step(0.0, -0.007, 0.0, *goal)
    assert g.phase == "align" and c.yaw_rate > 0.0


def test_a_new_goal_continues_from_the_command_being_followed():
    """Re-sending a goal, or a goal while walking, stepped the commands to 0 in one sample
    (the robot surged to 0.52 m/s in the goto scenario with the goal sent again)."""
    import types
    dt = 0.025
    params = CC.load_control_config()["handrail_intent"]["intent"]
    intent = IntentCore.from_params(params, dt=dt)
    pose = types.SimpleNamespace(x=0.0, y=0.0, yaw=0.0)
    intent.set_goal(3.0, 0.0, 0.0)
    for _ in range(200):
        v = intent.step(0.0, 0.0, pose).v_ff
    assert v == pytest.approx(params["goto"]["max_speed_mps"])
    intent.set_goal(3.0, 0.0, 0.0)  # the same goal again
    assert intent.step(0.0, 0.0, pose).v_ff == pytest.approx(v)
    walker = IntentCore.from_params(params, dt=dt)
    for _ in range(200):
        walk = walker.step(7.5, 7.5).v_ff
    assert walk == pytest.approx(0.4)  # 15 N: 0.4 m/s (Section 5)
    walker.set_goal(3.0, 0.0, 0.0)
    step = params["goto"]["max_accel_mps2"] * dt
    assert walker.step(7.5, 7.5, pose).v_ff == pytest.approx(walk, abs=step + 1e-12)


def test_go_to_ends_once_the_goal_is_reached_and_a_stop_drops_the_goal():
    import types
    dt = 0.025
    params = CC.load_control_config()["handrail_intent"]["intent"]
    intent = IntentCore.from_params(params, dt=dt)
    assert intent.mode == "walk"
    intent.set_goal(0.0, 0.0, 0.0)
    at_goal = types.SimpleNamespace(x=0.0, y=0.0, yaw=0.0)
    for k in range(200):
        cmd = intent.step(10.0, 10.0, at_goal)  # pushing: ignored in go-to mode
        if intent.mode == "walk":
            break
        assert cmd.v_ff == 0.0
    # 1 s within the hold radius to align, then 2 s within the bounds: reached
    # (samples 0-39 near, 39-118 align: the sample that aligns counts for both)
    assert intent.mode == "walk" and intent.goal is None and k == 118
    assert intent.step(10.0, 10.0).v_ff > 0.0  # the handrail walks the robot again
    # the motors get 0 V (a category-0 stop): the goal is dropped, the command is 0
    intent.set_goal(2.0, 0.0, 0.0)
    assert intent.mode == "goto" and intent.motors_off() is True
    assert intent.mode == "walk" and intent.goal is None and intent.v == 0.0
    assert intent.motors_off() is False


def test_the_mixer_refuses_non_finite_voltages():
    from twip_control.cores.mixer import Mixer
    m = Mixer(5.0)
    for bad in ((math.nan, 1.0), (1.0, math.inf), (np.array([1.0, math.nan]), np.zeros(2))):
        with pytest.raises(ParamError, match="not .*finite"):
            m.step(*bad)
    assert m.step(1.0, 2.0) == (1.5, -0.5, 1.0, 2.0)


def test_goto_yaw_rate_command_is_slew_limited_and_continues_from_what_was_followed():
    """A new goal 45 deg to the left stepped the yaw-rate command from 0 to 60 deg/s in one
    sample (the robot's yaw acceleration peaked at 876 deg/s^2 in the goto scenario); it now
    rises at max_turn_accel_dps2, and after the loops followed another command (a protective
    stop's ramp, IntentCore.follow) it continues from that one."""
    import types
    dt = 0.025
    g = GotoPlanner(0.5, 3.0, 0.2, 0.1, 60.0, 0.2, 10.0, 180.0, 0.005, dt=dt)
    rates = [g.step(0.0, 0.0, 0.0, 1.0, 1.0, math.pi / 4).yaw_rate for _ in range(20)]
    step = math.radians(180.0) * dt  # 4.5 deg/s per sample
    assert rates[0] == pytest.approx(step, abs=1e-12)
    assert np.diff(rates)[:12] == pytest.approx(step, abs=1e-12)  # 60 deg/s in 13.3 samples
    assert rates[-1] == pytest.approx(math.radians(60.0), abs=1e-12)  # then the saturation
    params = CC.load_control_config()["handrail_intent"]["intent"]
    intent = IntentCore.from_params(params, dt=dt)
    intent.set_goal(1.0, 1.0, math.pi / 4)
    intent.follow(0.0, -0.5)  # the loops followed a turn to the right
    pose = types.SimpleNamespace(x=0.0, y=0.0, yaw=0.0)
    r = intent.step(0.0, 0.0, pose).yaw_rate_ff
    limit = math.radians(params["goto"]["max_turn_accel_dps2"]) * dt  # the configured slew
    assert r == pytest.approx(-0.5 + limit, abs=1e-12)  # from -0.5 rad/s towards +60 deg/s


def test_config_errors_name_the_key():
    cfg = CC.load_control_config()
    bad = dict(cfg["handrail_intent"]["intent"], force_treshold_n=2.0)
    with pytest.raises(ParamError, match="intent.force_treshold_n"):
        IntentCore.from_params(bad)
    with pytest.raises(ParamError, match="mixer.motor_voltage_limit_v"):
        CC.build_mixer({"mixer": {"motor_voltage_limit_v": -1.0}})
    with pytest.raises(ParamError, match="cascade.loops"):
        CC.load_control_config(overrides={"cascade": {"loops": "bogus"}}) and CC.build_cascade(
            CC.load_control_config(overrides={"cascade": {"loops": "bogus"}}))
    with pytest.raises(ParamError, match="unknown node"):
        CC.load_control_config(overrides={"casade": {}})


def test_the_balance_voltage_limit_may_not_exceed_what_the_mixer_applies():
    # the anti-windup saw an unsaturated output the motors never got (balance 14 V, mixer 1.5)
    with pytest.raises(ParamError, match=r"voltage_limit_v=5.0: .*2 x mixer.motor_voltage_limit_v=1.5"):
        CC.load_control_config(overrides={"mixer": {"motor_voltage_limit_v": 1.5}})
    cfg = CC.load_control_config(overrides={"mixer": {"motor_voltage_limit_v": 2.5}})
    assert cfg["mixer"]["motor_voltage_limit_v"] == 2.5  # 2 x 2.5 = 5 V: allowed


def test_cascade_phases_must_alternate():
    cas = CC.build_cascade(CC.load_control_config())
    with pytest.raises(ParamError, match="before odometry"):
        cas.step(0.0)
    cas.odometry(0.01, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
    out = cas.step(0.0)
    assert out.v_ref == 0.0 and out.p == 0.0 and abs(out.v_psi) <= 5.0
    with pytest.raises(ParamError, match="before odometry"):
        cas.step(0.0)  # each step needs its own sample's odometry
    cas.odometry(0.01, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
    assert abs(cas.step(0.0).v_psi) <= 5.0


def test_the_stale_encoder_bridge_takes_the_last_unsaturated_integrator_as_balance_point():
    """cores/velocity.py trim: while psi_ref is saturated the back-calculation settles the
    integrator far from the balance point (lim + (T_t ki - kp) e); the bridge (CascadeCore.odometry_without_wheels) read that as
    the balance point (1.4-7 deg in a 30 N push) and its speed ran 0.55 m/s off in 2 s."""
    vl = VelocityLoop(0.2, 0.1, 0.025, math.radians(3.0), 0.15)
    for _ in range(40):
        vl.step(0.0, -0.01)  # small error: unsaturated, the trim follows the integrator
    assert vl.trim == vl.integ and abs(vl.psi_ref) < math.radians(3.0)
    before = vl.trim
    for _ in range(200):
        vl.step(0.0, -1.0)  # a large error: psi_ref saturated at the limit
    assert vl.psi_ref == pytest.approx(math.radians(3.0))
    # the integrator settles at lim + (T_t ki - kp) e (here -7.6 deg); the trim stays frozen
    assert abs(vl.integ - before) > math.radians(5.0) and vl.trim == before
    vl.step(0.0, -1.0, hold=True)
    assert vl.trim == before  # held: frozen too
    cas = CC.build_cascade(CC.load_control_config())
    cas.odometry(0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)
    cas.step(0.0)
    cas.velocity.integ, cas.velocity.trim = math.radians(7.0), math.radians(1.0)
    od = cas.odometry_without_wheels(math.radians(1.0), 0.0, 0.0, 0.0)
    assert od.v == pytest.approx(0.0, abs=1e-12)  # psi at the trim: no acceleration
    # batch: each plant's trim follows or freezes on its own
    vb = VelocityLoop(0.2, 0.1, 0.025, math.radians(3.0), 0.15, batch=2)
    for _ in range(100):
        vb.step(np.zeros(2), np.array([-0.01, -1.0]))
    assert vb.trim[0] == vb.integ[0] and vb.trim[1] == 0.0 != vb.integ[1]


def test_the_catch_keeps_the_reference_within_the_psi_ref_limit_and_start_values_are_checked():
    cfg = CC.load_control_config()
    cas = CC.build_cascade(cfg)
    bal = cas.balance
    assert bal.reference_limit == cas.velocity.limit == pytest.approx(math.radians(3.0))
    seen = []
    step = bal.lti.step
    bal.lti.step = lambda e: seen.append(e) or step(e)
    bal.reset()
    psi = math.radians(-9.5)
    for _ in range(4):  # a catch from -9.5 deg with psi_ref at -3 deg: -4 deg before
        bal.step(math.radians(-3.0), psi)
    refs = [math.degrees(e + psi) for e in seen]
    assert refs == [pytest.approx(-3.0)] * 4
    for key, value, words in (("balance", {"catch_offset_deg": 4.0}, "catch_offset_deg=4"),
                              ("velocity", {"initial_psi_ref_deg": 8.0},
                               "initial_psi_ref_deg=8"),
                              ("velocity", {"tracking_time_s": 0.005}, "tracking_time_s=0.005")):
        with pytest.raises(ParamError, match=words):
            CC.build_cascade(CC.load_control_config(overrides={"cascade": {key: value}}))


def test_the_cascade_takes_batch_masks_for_the_walker_and_the_stop_ramp():
    cfg = CC.load_control_config()
    one = [CC.build_cascade(cfg) for _ in range(2)]
    many = CC.build_cascade(cfg, batch=2)
    flags = (True, False)
    for k in range(30):
        psi = 0.01 * math.sin(0.3 * k)
        outs = []
        for c, rel in zip(one, flags):
            c.odometry(psi, 0.0, 0.0, 0.0, 0.01 * k, 0.01 * k, 0.4, 0.4)
            outs.append(c.step(0.1, 0.0, walker_release=rel).v_psi)
        many.odometry(np.full(2, psi), np.zeros(2), np.zeros(2), np.zeros(2), np.full(2, 0.01 * k),
                      np.full(2, 0.01 * k), np.full(2, 0.4), np.full(2, 0.4))
        got = many.step(np.full(2, 0.1), np.zeros(2), walker_release=np.array(flags)).v_psi
        assert got.tolist() == outs


def _gated_run(gate_deg, pitches, v_ff=0.1):
    """A velocity-loop cascade (w = 0: wheels and pitch rate still) fed ``pitches``; per sample
    (was the balance voltage saturated after the previous sample, psi_ref, integrator)."""
    cas = CC.build_cascade(CC.load_control_config(
        overrides={"cascade": {"outer_gate_deg": gate_deg, "loops": "velocity"}}))
    rows = []
    for p in pitches:
        lti = cas.balance.lti
        sat_before = lti.u != lti.u_sat
        cas.odometry(p, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        o = cas.step(v_ff)
        rows.append((sat_before, o.psi_ref, cas.velocity.integ))
    return cas, rows


def test_outer_gate_holds_psi_ref_while_the_balance_loop_saturates():
    # cores/cascade.py: with outer_gate_deg > 0 the velocity loop holds psi_ref and its
    # integrator while V_psi saturated (previous sample) or |psi_ref - psi| > gate
    v_ff = 0.1
    pitches = [0.0] * 3 + [math.radians(-12.0)] * 20 + [0.0] * 15  # a lean saturates V_psi
    cas, rows = _gated_run(89.0, pitches, v_ff)  # angle gate never trips here: saturation only
    kp, ki, dt = cas.velocity.kp, cas.velocity.ki, cas.dt
    ref, integ, held = 0.0, 0.0, 0
    for k, (sat_before, psi_ref, i) in enumerate(rows):
        if sat_before:  # held: exactly the previous values
            held += 1
            assert psi_ref == ref and i == integ, k
        else:  # e = v_ff (w = 0): psi_ref = kp e + I, I += dt ki e (far inside the limit)
            assert psi_ref == pytest.approx(kp * v_ff + integ, abs=1e-15), k
            assert i == pytest.approx(integ + dt * ki * v_ff, abs=1e-15), k
            integ = i
        ref = psi_ref
    assert held >= 8 and not rows[-1][0]
    assert rows[-1][2] > rows[-2][2] and rows[-1][1] > rows[-2][1]  # released again
    # gate 0 (off): the same run integrates on every sample, saturated or not
    cas0, rows0 = _gated_run(0.0, pitches, v_ff)
    assert sum(r[0] for r in rows0) >= 8
    assert [r[2] for r in rows0] == [pytest.approx((k + 1) * dt * ki * v_ff, abs=1e-15)
                                     for k in range(len(pitches))]


def test_outer_gate_holds_psi_ref_while_the_pitch_is_far_from_it():
    v_ff, gate = 0.1, 0.5
    cas, _ = _gated_run(0.0, [0.0])
    ref0 = cas.velocity.kp * v_ff  # first psi_ref: 0.92 deg, beyond the 0.5 deg gate from 0
    assert math.degrees(ref0) > gate
    near = ref0 - math.radians(0.3)  # within the gate of it
    pitches = [0.0] * 5 + [near] * 10
    cas, rows = _gated_run(gate, pitches, v_ff)
    kp, ki, dt = cas.velocity.kp, cas.velocity.ki, cas.dt
    assert not any(r[0] for r in rows)  # V_psi never saturates: the angle alone holds
    assert rows[0][1] == pytest.approx(ref0, abs=1e-15)
    for k in range(1, 5):  # |psi_ref - 0| > gate: held
        assert rows[k][1] == rows[0][1] and rows[k][2] == rows[0][2]
    integ = rows[0][2]
    for k in range(5, len(pitches)):  # the pitch within the gate of psi_ref: released
        assert abs(rows[k - 1][1] - near) < math.radians(gate)
        assert rows[k][1] == pytest.approx(kp * v_ff + integ, abs=1e-15)
        assert rows[k][2] == pytest.approx(integ + dt * ki * v_ff, abs=1e-15)
        integ = rows[k][2]


def test_velocity_loop_regulates_the_momentum_speed():
    # cascade.momentum_lever_m = lambda: the velocity loop is fed w = v + lambda dpsi, so a pitch
    # rate with the wheels at rest moves psi_ref exactly as that speed would (docs/model.md)
    cfg = CC.load_control_config()
    lam = cfg["cascade"]["momentum_lever_m"]
    assert lam > 0
    out = {}
    for lever in (0.0, lam):
        c = CC.load_control_config(overrides={"cascade": {"momentum_lever_m": lever,
                                                          "loops": "velocity"}})
        cas = CC.build_cascade(c)
        # pitching at 0.4 rad/s with the wheels still: the encoders (relative to the body) turn
        # at -0.4 rad/s, so the odometry's v is 0
        od = cas.odometry(0.0, 0.4, 0.0, 0.0, 0.0, 0.0, -0.4, -0.4)
        assert od.v == 0.0
        co = cas.step(0.0)
        assert co.w == pytest.approx(lever * 0.4) and co.v == 0.0  # /cascade/state's w and v
        out[lever] = co.psi_ref
    ref = VelocityLoop(cas.velocity.kp, cas.velocity.ki, cas.velocity.dt, math.radians(3.0),
                       cas.velocity.tt, speed_filter_tc_s=cfg["cascade"]["velocity"][
                           "speed_filter_tc_s"])
    assert out[0.0] == 0.0
    assert out[lam] == pytest.approx(ref.step(0.0, lam * 0.4)) and out[lam] < 0
    for bad in (-0.1, 2.0, True, "0.5"):
        with pytest.raises(ParamError, match="cascade.momentum_lever_m"):
            CC.build_cascade(CC.load_control_config(
                overrides={"cascade": {"momentum_lever_m": bad}}))


def test_stale_encoder_bridge_carries_the_momentum_speed():
    # without wheel angles the cascade integrates w' = kappa (psi - trim) and feeds the velocity
    # loop that w: v = w - lambda dpsi, so a pitch rate alone does not change the carried w
    cfg = CC.load_control_config()
    lam, kap = cfg["cascade"]["momentum_lever_m"], cfg["cascade"]["pitch_to_accel_mps2"]
    cas = CC.build_cascade(cfg)
    od = cas.odometry(0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0)
    cas.step(0.0)
    w0 = od.v + lam * od.pitch_rate
    trim = cas.velocity.integ
    psi, dpsi = math.radians(2.0), -0.5
    od1 = cas.odometry_without_wheels(psi, dpsi, 0.0, 0.0)
    w1 = od1.v + lam * od1.pitch_rate
    assert w1 == pytest.approx(w0 + cas.dt * kap * (psi - trim), abs=1e-12)
    assert od1.v == pytest.approx(w1 - lam * dpsi, abs=1e-12)
    assert abs(od1.v - (od.v + cas.dt * kap * (psi - trim))) > 0.1  # not the old v bridge
    cas.step(0.0)


def test_intent_turns_only_with_both_hands_on_the_handrail():
    # one grip at 0 N (a hand off, or its sensor unplugged) must not read the other hand's push
    # as a twist (T = (F_r - F_l) d): no turn, no walk; both hands on, the same twist turns
    cfg = CC.load_control_config()
    it = CC.build_intent(cfg)
    for _ in range(80):
        c = it.step(10.0, 0.0)
    assert c == (0.0, 0.0, 0.0, 0.0)
    for _ in range(80):
        c = it.step(3.0, 0.5)  # walk_assist's twist: both grips on
    assert math.degrees(c.yaw_rate_ff) == pytest.approx(-15.0)
    batch = CC.build_intent(cfg)
    for _ in range(80):
        cb = batch.step(np.array([10.0, 3.0]), np.array([0.0, 0.5]))
    assert cb.yaw_rate_ff[0] == 0.0 and math.degrees(cb.yaw_rate_ff[1]) == pytest.approx(-15.0)
    with pytest.raises(ParamError, match="min_grip_n=2.5: must be below force_threshold_n"):
        CC.build_intent(CC.load_control_config(overrides={"handrail_intent": {"intent": {
            **cfg["handrail_intent"]["intent"], "min_grip_n": 2.5}}}))


def test_intent_refuses_non_finite_grip_forces_whatever_their_order():
    # min(3, nan) is 3 but min(nan, 3) is nan: Eq. (32) must not decide on the argument order
    cfg = CC.load_control_config()
    for f_l, f_r in ((3.0, math.nan), (math.nan, 3.0), (math.inf, 3.0)):
        it = CC.build_intent(cfg)
        with pytest.raises(ParamError, match="not all finite"):
            it.step(f_l, f_r)
        assert it.step(3.0, 3.0).v_ff > 0.0  # the refused sample left no state behind
    with pytest.raises(ParamError, match="not all finite"):
        CC.build_intent(cfg).step(np.array([3.0, 3.0]), np.array([3.0, math.nan]))


def _stop_ramp_p_ref(wheels: bool, hands_off: bool = False, cas=None):
    """p_ref of a cascade through a walk at 0.4 m/s, then the supervisor's stop ramp
    (walker_release False, or True with ``hands_off``) to v_ff = 0 and 20 samples more, the
    robot still rolling at 0.4 m/s: with its wheels measured, or carried on by the pitch (stale
    encoders). Returns p_ref at the sample v_ff reached 0 and at the end."""
    cas = cas or CC.build_cascade(CC.load_control_config())
    r, dt, v = 0.1524, cas.dt, 0.4
    k, v_ff, at_zero = 0, v, None
    for n in range(100):
        if n >= 40:
            v_ff = max(0.0, v_ff - 0.8 * dt)  # the supervisor's ramp at decel_max
        ang = v * k * dt / r
        if n < 40 or wheels:
            cas.odometry(0.0, 0.0, 0.0, 0.0, ang, ang, v / r, v / r)
        else:
            cas.odometry_without_wheels(0.0, 0.0, 0.0, 0.0)
        out = cas.step(v_ff, 0.0, walker_release=n < 40 or hands_off, stop_ramp=n >= 40)
        if v_ff == 0.0 and at_zero is None:
            at_zero = out.p_ref
        k += 1
    return at_zero, out.p_ref, out.p


def test_the_stop_ramp_moves_the_hold_point_ahead_unless_the_speed_is_pitch_carried():
    """During the supervisor's stop ramp the hold point moves ahead to where the robot can
    stop (left where the ramp ended it pulled the robot back towards the walker), but not on
    the pitch-carried speed of stale encoders (that open-loop estimate drifts)."""
    at_zero, end, p = _stop_ramp_p_ref(wheels=True)
    assert end > at_zero + 0.1 and end > p  # still ahead of a robot that has not stopped
    at_zero, end, p = _stop_ramp_p_ref(wheels=False)
    assert end == at_zero


def test_a_walk_ending_in_the_stop_ramp_with_the_hands_off_puts_the_lean_back():
    """The velocity loop keeps the lean learnt against the push when a walk ends in the
    supervisor's ramp while hands are on the grips (they may push on), and puts it back, as
    after a let-go, when they are off (kept, an e-stop pressed just after letting go rolled
    the robot 0.21 m back towards the walker instead of 0.13 m: a reviewer's harness). The hold
    point follows the stop either way, except on a pitch-carried speed."""
    for hands_off in (False, True):
        cas = CC.build_cascade(CC.load_control_config())
        at_zero, end, p = _stop_ramp_p_ref(wheels=True, hands_off=hands_off, cas=cas)
        assert end > at_zero + 0.1 and end > p
        # the walk began at sample 0: what the integrator learnt since is put back at the
        # walk's end (VelocityLoop.walk_edge) only with the hands off, else kept for later
        assert cas.velocity.unrestored is not hands_off
        at_zero, end, p = _stop_ramp_p_ref(wheels=False, hands_off=hands_off)
        assert end == at_zero  # never on the drifting pitch-carried speed


def test_motors_at_zero_volts_hold_the_loops_and_the_odometry_runs_on():
    """safety.applied_voltage: a 0 V command on both motors (the mixer gating) holds the loops
    at their start state (CascadeCore.reset_loops), so nothing winds up; the odometry is kept."""
    from twip_control.safety.applied_voltage import AppliedVoltage
    a = AppliedVoltage()
    assert not a.gated  # nothing seen yet: the loops run (offline, or before the mixer)
    a.observe(50, 0.0, 0.0)
    assert a.gated
    a.observe(25, 1.0, 1.0)  # older than the newest: ignored
    assert a.gated
    a.observe(75, 0.0, -0.3)
    assert not a.gated

    def run(hold: bool, n=120):
        cas = CC.build_cascade(CC.load_control_config())
        r, dt = 0.1524, cas.dt
        for k in range(n):  # held still at 2 deg, the wheels rolled forward 1 m over 3 s
            ang = (k / n) / r
            od = cas.odometry(math.radians(2.0), 0.0, 0.0, 0.0, ang, ang, 0.0, 0.0)
            if hold:
                cas.reset_loops()
            out = cas.step(0.0, 0.0)
        return cas, od, out
    wound, _, out_w = run(hold=False)
    held, od, out_h = run(hold=True)
    assert abs(out_w.v_psi) == pytest.approx(5.0)  # wound up to the voltage limit
    assert out_w.p_ref == 0.0  # the hold point stayed where the first sample put it
    assert abs(out_h.v_psi) < 2.0 and held.velocity.integ == 0.0
    assert out_h.p_ref == od.s and od.s == pytest.approx(1.0, rel=0.01)  # here, not 1 m back
    assert wound.odom.state.s == held.odom.state.s  # the odometry ran on in both


def test_the_intent_follows_the_command_the_loops_follow():
    """IntentCore.follow: after a protective stop (the loops followed the supervisor's ramp)
    or 0 V on the motors, the walk command rises from there at the walk limits, not at once
    to the hands' speed."""
    it = CC.build_intent(CC.load_control_config())
    for _ in range(120):
        c = it.step(7.5, 7.5)
    assert c.v_ff == pytest.approx(0.4)
    for _ in range(40):  # the stop ramp, hands still pushing
        it.step(7.5, 7.5)
        it.follow(0.0, 0.0)
    c = it.step(7.5, 7.5)
    up = CC.load_control_config()["handrail_intent"]["intent"]["walk_accel_mps2"] * 0.025
    assert c.v_ff == pytest.approx(up)  # one slew step from the ramp's end, not 0.4
    with pytest.raises(ParamError, match="follow v_ff=nan"):
        it.follow(math.nan, 0.0)


def test_a_walk_after_an_unrestored_stop_keeps_the_rest_balance_point():
    """A walk ended by the stop ramp keeps its learnt lean (the walker may still push); the
    walk that begins after the reset must not store that lean as the rest balance point, or the
    next let-go restores the push lean and rolls back towards the walker."""
    for batch in (None, 2):
        v = VelocityLoop(0.16, 0.1, 0.025, math.radians(3.0), 0.15, batch=batch,
                         restore_balance_point_after_walk=True)
        arr = (lambda x: np.array([x, x])) if batch else (lambda x: x)
        v.integ = arr(0.017)  # at rest
        v.walk_edge(arr(False))
        v.walk_edge(arr(True))
        v.integ = arr(-0.02)  # learnt against the push
        v.walk_edge(arr(False), restore=False)  # the stop ramp ended the walk
        v.walk_edge(arr(True))  # reset, hands still on: a walk begins
        v.integ = arr(-0.025)
        v.walk_edge(arr(False))  # let go
        assert np.all(v.integ == 0.017), v.integ
        v.walk_edge(arr(True))  # the next walk stores the rest value again
        v.integ = arr(0.03)
        v.walk_edge(arr(False))
        assert np.all(v.integ == 0.017)


def _balance(**catch):
    from twip_control.cores.balance import BalanceLoop
    params = dict(CC.load_control_config()["cascade"]["balance"], **catch)
    return BalanceLoop.from_params(params)


def test_the_balance_catch_offsets_the_reference_for_its_time_after_a_large_start():
    """A start with |psi_ref - psi| >= catch_threshold_deg moves the reference catch_offset_deg
    towards the starting side for catch_time_s, then not; a small start does not; a reset
    re-arms it. Checked against the same loop with the offset applied by hand."""
    off, thr, t_c = 1.0, 4.0, 0.2
    loop, plain = _balance(), _balance(catch_offset_deg=0.0)
    n_c = round(t_c / loop.dt)
    assert n_c == 8 and loop.catch_samples == n_c and plain.catch_samples == 0
    for start in (-9.5, 6.0):
        loop.reset()
        plain.reset()
        side = math.copysign(math.radians(off), start)
        for k in range(20):
            psi = math.radians(start) * (1.0 - k / 20)
            got = loop.step(0.0, psi)
            want = plain.step(side if k < n_c else 0.0, psi)
            assert got == want, (start, k)
    loop.reset()
    plain.reset()
    for k in range(20):  # below the threshold: no catch
        psi = math.radians(thr - 0.5)
        assert loop.step(0.0, psi) == plain.step(0.0, psi)


def test_the_balance_catch_is_the_same_for_a_batch_and_checks_its_parameters():
    loop = _balance()
    one = [_balance() for _ in range(3)]
    from twip_control.cores.balance import BalanceLoop
    batch = BalanceLoop.from_params(CC.load_control_config()["cascade"]["balance"], batch=3)
    starts = np.radians([-9.5, 2.0, 7.0])
    for k in range(12):
        psi = starts * (1.0 - k / 12)
        got = batch.step(np.zeros(3), psi)
        assert np.array_equal(got, [o.step(0.0, float(p)) for o, p in zip(one, psi)])
    assert loop.catch is None  # not started yet
    for key, bad in (("catch_threshold_deg", 0.0), ("catch_offset_deg", -1.0),
                     ("catch_time_s", 5.0)):
        with pytest.raises(ParamError, match=f"cascade.balance.{key}"):
            _balance(**{key: bad})


def test_the_balance_catch_starts_at_the_sample_the_motors_engage():
    """While the motors get 0 V the cascade node resets its loops before every step, judged by
    the previous sample's motor command (nodes/cascade.py, tests/test_loops_hold.py): the step
    of the sample the motors engage at still follows a reset and its voltage is applied. The
    catch is decided again at each reset, and its window runs catch_time_s from that sample,
    as on a start without gating (an offline run)."""
    cas_gated = CC.build_cascade(CC.load_control_config())
    cas_plain = CC.build_cascade(CC.load_control_config())
    n_c = cas_gated.balance.catch_samples
    psi = math.radians(-9.5)

    def step(cas, reset):
        cas.odometry(psi, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if reset:
            cas.reset_loops()
        return cas.step(0.0, 0.0).v_psi, cas.balance.catch_left
    for _ in range(5):  # motors at 0 V: each step follows a reset
        step(cas_gated, True)
    # the engagement sample (its step still follows a reset), then the applied samples after
    gated = [step(cas_gated, k == 0) for k in range(n_c + 3)]
    plain = [step(cas_plain, False) for k in range(n_c + 3)]
    assert [c for _, c in gated] == [c for _, c in plain]
    assert [c for _, c in plain][n_c - 1] == 0 and [c for _, c in plain][n_c - 2] == 1
    assert gated[0][0] == plain[0][0]  # the same first applied voltage: the catch's included
