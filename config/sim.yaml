# Plant-simulation parameters (twip_sim.plant.PlantSimCore, the plant_sim node and `twip sim`),
# ROS 2 parameter-file format. Device characteristics shared with the drivers (encoder
# resolution, FSR curve) live in config/control.yaml "/**: devices"; the plant's physical
# parameters in config/plant_<name>.yaml. Every key is required.
plant_sim:
  ros__parameters:
    params: paper                  # plant parameter set: config/plant_<name>.yaml (paper | table1)
    integration_rate_hz: 1000.0    # RK4 substeps of the nonlinear model (>= 1 kHz, issue 4)
    actuation_delay_s: 0.003       # command of sample k applied at t_k + delay (design budget 5 ms)
    motor_voltage_limit_v: 5.0     # motor driver clamp per motor (ours: Section 3 bounds the
                                   # balance command |V_psi| <= 5 V "based on the hardware
                                   # constraints"; the paper states no per-motor clamp)
    balance_point_deg: 0.0         # CoG offset: the IMU pitch at which the robot balances
    noise: true                    # sensor noise and bias on (quantization is always on)
    hand_push_fraction: 0.05       # share of the measured grip force that pushes the body
                                   # horizontally (docs/simulation.md, "User's hands"): a walking
                                   # user moves with the robot; > ~0.1 cannot be held within the
                                   # 3 deg psi_ref limit (moment balance about the contact point)
    floor_contact_deg: 80.0        # body pitch at which the fallen frame rests on the floor
                                   # (assumption: the handrail frame meets the floor before the
                                   # mast lies flat; < 90, where the IMU's Euler yaw is undefined)
    imu:                           # Bosch BNO055 (ref. [33])
      output_rate_hz: 100.0        # fusion output data rate (NDOF mode)
      angle_lsb_deg: 0.0625        # Euler output 1/16 deg per LSB
      gyro_lsb_dps: 0.0625         # gyro output 1/16 dps per LSB
      accel_lsb_mps2: 0.01         # accelerometer 1/100 m/s^2 per LSB
      angle_noise_deg: 0.03        # white noise on the fused pitch/yaw (assumption, 1 sigma)
      gyro_noise_density_dps_rthz: 0.014   # datasheet rate noise density
      gyro_bandwidth_hz: 32.0      # datasheet default gyro filter bandwidth
      gyro_bias_dps: 0.1           # 1 sigma of a constant rate offset left after calibration
    fsr:
      noise_counts: 2.0            # ADC noise, 1 sigma, counts
      force_noise_rel: 0.02        # force-proportional noise (FSR repeatability), 1 sigma
