# Control-core and driver parameters (twip_control.cores, twip_drivers.cores), ROS 2 parameter-file
# format: one section per node, plus "/**" for what several nodes share. Gains of the loops and the
# control rate live in config/design.yaml (design.velocity, design.position, design.rate_hz).
# Every key is required; the cores refuse unknown or missing keys by name.
/**:
  ros__parameters:
    devices:
      # Properties of the physical devices: the driver conversions and the simulator's sensor
      # models (twip_sim.sensors) read the same numbers, so they cannot drift apart.
      imu:
        pitch_offset_deg: 0.0      # known IMU mounting offset subtracted by the driver (calibration)
      encoder:
        counts_per_rev: 4096       # absolute wheel encoders (Section 2); 12 bit assumed (not printed)
      fsr:
        # Handrail FSRs (ref. [38], FSR guide): R_fsr = ref_ohm (F / ref_force_n)^-exponent in a
        # divider with divider_ohm, read by the Arduino Due's 12-bit ADC (the Due: Section 2;
        # 12 bit: its datasheet, ref. [34]; the FSRs: Section 5)
        adc_full_scale: 4095.0     # ADC counts at the full-scale voltage (12 bit: 2^12 - 1)
        divider_ohm: 10000.0       # divider resistor R_M, Ohm (assumption: not in the paper)
        ref_ohm: 30000.0           # ~30 kOhm at 1 N (FSR guide resistance-force curve)
        ref_force_n: 1.0           # the force at which the FSR reads ref_ohm, N
        exponent: 0.9              # log-log slope slightly below 1: the FSR nonlinearity
        min_counts: 8.0            # below: no hand on the grip, 0 N
cascade:
  ros__parameters:
    loops: position                # position (Fig. 8, 11) | velocity (Fig. 6a) | balance (Fig. 4a)
    outer_gate_deg: 0.0            # hold psi_ref while V_psi saturates or |psi_ref - psi| > gate (0 = off)
    pitch_to_accel_mps2: 5.03      # stale encoders: w' = this x (psi - balance point) carries the
                                   # momentum speed on (kappa, paper params; docs/safety.md)
    momentum_lever_m: 0.4956       # lambda: the velocity loop regulates w = v + lambda dpsi, the speed
                                   # of the angular momentum about the wheel contact (paper params;
                                   # docs/model.md "The momentum speed"; 0 = the wheel speed v)
    balance:
      voltage_limit_v: 5.0         # |V_psi| <= 5 V, Section 3 (Fig. 4a: hardware constraint)
      anti_windup: observer        # observer | hanus | none (cores/lti.py; the delivered psi
                                   # controller has zeros at z = 1, so Hanus is not stable)
      aw_q: 1.0                    # dual-Riccati weights of the observer anti-windup gain
      aw_r: 1.0                    # its measurement-noise weight (with aw_q: the observer
                                   # gain's speed)
      catch_threshold_deg: 4.0     # a start with |psi_ref - psi| >= this is a catch (not in the
                                   # paper; cores/balance.py)
      catch_offset_deg: 1.0        # during a catch the reference moves this far towards the
                                   # starting side (0 = off): psi overshoot 1.64 -> 0.77 deg
                                   # from psi(0) = -9.5 deg (docs/simulation.md)
      catch_time_s: 0.2            # for this long after the start (8 samples at 40 Hz)
    velocity:
      psi_ref_limit_deg: 3.0       # |psi_ref| <= 3 deg, Section 4.1
      tracking_time_s: 0.15        # back-calculation time (0 = the integral time kp/ki, 1.6 s
                                   # for the delivered C_v; 1 s for Eq. 15's 0.0335 (s + 1)/s):
                                   # 0.15 s unwinds the integrator within ~6 samples
                                   # after a stop at the angle limit (walk-assist release)
      initial_psi_ref_deg: 0.0     # integrator start (the balance point is unknown: 0)
      speed_filter_tc_s: 0.2       # low-pass on the measured speed (0 = off, the paper's loop;
                                   # 0.2 s with the delivered outer loops, config/design.yaml)
      restore_balance_point_after_walk: true  # when a walk command ends, the integrator returns
                                   # to its value from before the walk: the lean it learnt against
                                   # the walker's push ends with the push (cores/velocity.py)
    position:
      speed_limit_mps: 0.3         # |V_ref| <= 0.3 m/s, Section 4.2
      walk_speed_limit_mps: 0.5    # walk mode (v_ff != 0) limit; deviation documented in position.py
      walk_backward_limit_mps: 0.2 # walk mode limit backwards, towards the walker
                                   # (= handrail_intent walk_backward_limit_mps)
      max_walk_error_m: 0.1        # hold point may lead/trail the robot by this much while walking
      stop_decel_mps2: 0.35        # after a walk the hold point moves ahead to where the robot
                                   # stops at this deceleration (0 = off; cores/position.py): about
                                   # kappa x 4 deg, the 3 deg lean limit behind a 1 deg balance
                                   # point; chosen on the measured stop/roll-back trade
                                   # (docs/simulation.md "Letting go")
    odometry:
      wheel_radius_m: 0.1524       # r, Table 1
      track_width_m: 0.569         # W, Table 1
steering:
  ros__parameters:
    voltage_limit_v: 5.0           # |V_phi| limit of the steering output (ours: the paper gives
                                   # none; the 5 V of Section 3's |V_psi| bound)
    anti_windup: observer          # observer | hanus | none (cores/lti.py), as the balance loop's
    aw_q: 1.0                      # dual-Riccati weights of the observer anti-windup gain (state)
    aw_r: 1.0                      # and measurement noise
    max_heading_error_deg: 30.0    # heading reference may lead the heading by at most this much
mixer:
  ros__parameters:
    motor_voltage_limit_v: 5.0     # per motor |V_l|, |V_r| with pitch priority (ours: Eq. 23-26
                                   # have no saturation; 5 V as Section 3's |V_psi| bound)
handrail_intent:
  ros__parameters:
    force_timeout_s: 0.05          # wall s: grips of a sample not both in by then -> 0 N (stale
                                   # force sensors = hands off, issue 6); lockstep runs: 0.3
    one_sided_grip_warn_s: 2.0     # sim s: one grip under min_grip_n while the other pushes
                                   # (>= force_threshold_n) this long -> WARN on /diagnostics
                                   # naming it (a hand off or the sensor unplugged; no walk)
    intent:
      mode: walk                   # walk (handrail forces) | goto (a goal on /goal_pose switches too)
      force_threshold_n: 2.0       # Eq. (32): F = 0 unless min(|F_l|, |F_r|) >= 2 N
      sensor_half_distance_m: 0.2  # d of Eq. (33) (no value printed: 0.2 m assumed); must match
                                   # the handrail (plant d_handrail)
      walk_reference_force_n: 15.0   # Section 5: "about 0.4 m/s when F is about 15 N"
      walk_reference_speed_mps: 0.4  # m/s at walk_reference_force_n (Section 5: about 0.4 m/s)
      walk_speed_limit_mps: 0.5    # walk mode speed limit
      walk_backward_limit_mps: 0.2 # walking backwards (pulling the handrail): at most this fast;
                                   # = safety walk_limits v_max_backward
      turn_reference_torque_nm: 0.5  # Section 5: "about 15 deg/s when T is about 0.5 Nm"
      turn_reference_rate_dps: 15.0  # deg/s at turn_reference_torque_nm (Section 5: about 15 deg/s)
      max_turn_rate_dps: 30.0      # deg/s: the walk-mode yaw-rate command limit (ours)
      torque_deadband_nm: 0.1      # |T| below: no turn (sensor noise); not in the paper
      min_grip_n: 0.3              # no turn unless both grips read at least this (a hand off, or
                                   # an unplugged sensor reading 0 N, is no twist); not in the paper
      walk_accel_mps2: 0.5         # walk command slew limit when speeding up (issue 6, not in the paper)
      walk_decel_mps2: 0.8         # walk command slew limit when slowing down (0.5 m/s -> 0 in 0.63 s)
      turn_accel_dps2: 86.0        # yaw-rate command, deg/s^2 (1.5 rad/s^2)
      goto:
        distance_gain: 0.5         # 1/s: forward speed per metre ahead
        heading_gain: 3.0          # 1/s: yaw rate per radian of heading error
        max_speed_mps: 0.2         # below the Section 4.2 limit of 0.3 m/s
        max_accel_mps2: 0.1        # speed-command slew limit (smooth profile for the slow outer loops)
        max_turn_rate_dps: 60.0    # "a swift turn" (Fig. 12d)
        arrive_radius_m: 0.2       # closer: forwards or backwards to the goal, whichever turns less
        hold_radius_m: 0.005       # closer: heading held; after 1 s this close, turn on the
                                   # spot to the goal heading (cores/goto.py)
        heading_gate_deg: 10.0     # drive (forwards, or backwards near the goal) only when facing
                                   # the heading target within this
        max_turn_accel_dps2: 180.0 # yaw-rate command slew, deg/s^2: heading_gain x
                                   # max_turn_rate_dps, so only steps are limited (a new goal)
