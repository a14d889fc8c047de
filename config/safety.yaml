# Safety supervisor (twip_control/nodes/supervisor.py over twip_control.safety.SafetyStage),
# ROS 2 parameter-file format. Rules, defaults and the tests of each rule: docs/safety.md.
# Every threshold is a parameter; the cores refuse unknown keys and unsafe values by name.
# The control period is design.rate_hz (config/design.yaml), never set here.
safety_supervisor:
  ros__parameters:
    pair_intent: true              # pair /handrail/intent with the sensors of each sample
    late_periods: 1                # a sample whose inputs are incomplete is decided this many
                                   # control periods after its stamp (clock-driven), with the
                                   # newest input of each kind (stale ones then count as stale)
    input_timeout_s: 0.06          # wall s: a sample still incomplete this long after its first
                                   # input is decided with the newest inputs (a lost message must
                                   # not stall the mixer); > handrail_intent force_timeout_s
    safety:
      supervisor:
        fall_angle_deg: 25.0       # |pitch| beyond: fallen, motors off, latched (issue 6)
        engage_angle_deg: 5.0      # re-arm hysteresis: balance only once upright within this
        engage_samples: 5          # consecutive samples within engage_angle_deg before balancing
        imu_max_age_periods: 3.0   # stale IMU: motors off (issue 6)
        encoder_max_age_periods: 3.0  # stale encoders: balance only, controlled stop
        force_max_age_periods: 3.0    # stale force sensors: hands off
        hands_on_samples: 2        # consecutive samples with a grip detected (safety.grip) before
                                   # walking (0.05 s at 40 Hz)
        hands_off_samples: 4       # consecutive samples without a grip before the controlled
                                   # stop (0.1 s at 40 Hz)
        standstill_speed: 0.02     # m/s: below this the robot counts as standing still
        standstill_samples: 8      # consecutive samples below standstill_speed to count as
                                   # standing still (0.2 s at 40 Hz)
      grip:
        on_threshold: 3.0          # N, above the paper's 2 N intent threshold (Eq. 32)
        off_threshold: 1.5         # N: a grip below this counts as released (hysteresis,
                                   # below on_threshold)
      walk_limits:
        v_max_forward: 0.5         # m/s, = handrail_intent walk_speed_limit_mps
        v_max_backward: 0.2        # m/s
        accel_max: 0.5             # m/s^2
        decel_max: 0.8             # m/s^2: 0.5 m/s -> 0 in 0.63 s, about 0.16 m
        yaw_rate_max: 1.0472       # rad/s (60 deg/s: the go-to planner's max_turn_rate_dps; the
                                   # walk mode turns at most 30; the supervisor refuses limits
                                   # below the intent's, both modes)
        yaw_accel_max: 3.1416      # rad/s^2 (180 deg/s^2: the go-to planner's turn slew,
                                   # max_turn_accel_dps2; the walk mode's is 86; the
                                   # supervisor refuses slews below the intent's)
# The mixer's side of the safety chain (twip_control/nodes/mixer.py; docs/safety.md): defaults
# of its parameters (a --params-file value overrides them). `twip launch` scenarios set
# auto_arm: true (the offline simulator starts balancing); on the robot keep it false.
mixer:
  ros__parameters:
    use_supervisor: true           # gate the motors with /safety/state of the same stamp
    auto_arm: false                # arm the supervisor at start, drive until it first engages
    watchdog_timeout_s: 0.1        # no fresh command within this (sample time) -> 0 V (issue 6)
    input_timeout_s: 0.5           # wall s an incomplete sample waits for the watchdog's answer
