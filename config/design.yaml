# Robust design parameters (twip_control.design; report: docs/design.md, `twip design`).
# ROS 2 parameter-file format; every key is required and checked by
# twip_control.design.config.load_design_config (unknown or mistyped keys are named).
/**:
  ros__parameters:
    design:
      rate_hz: 40.0                # balance/steering loop rate; the paper ran Ts = 0.025 s (Section 2)
      delay_budget_s: 0.005        # worst computation delay (sample -> voltage) the loops must tolerate
      varying_delay_max_s: 0.015   # twip design certifies every loop (linear) for any delay sequence in
                                   # [0, this] (a delay that varies from sample to sample): the
                                   # graph's measured p99 here is 7-14.5 ms (docs/design.md)
      suboptimality: 1.1           # gamma = factor * gamma_min (MATLAB ncfsyn default 1.001 leaves a ~-3e4 rad/s pole)
      discretization: tustin_prewarp   # tustin | tustin_prewarp (at the continuous loop crossover)
      include_sampling_delay: true # design on W G e^{-s(Ts/2 + delay)} (first-order Pade): the ZOH costs Ts/2
      # Weights W = weight_gain (s + weight_zero_rad_s) / ((s - weight_pole_rad_s)(weight_tc_s s + 1));
      # weight_zero_rad_s = weight_pole_rad_s = 0 drops the low-frequency factor (the paper's form).
      balance:
        # The paper's Eq. (8), 200/(0.01 s + 1), crosses over near 48 rad/s and does not survive
        # Ts = 0.025 s; without a low-frequency factor no weight survives the friction corner of
        # the sweep (f_bw = 3 cuts the plant gain below 3 rad/s by 4x). The factor (s + 4)/(s - 0.1)
        # puts the unstable controller pole that parity interlacing forces into the weight and
        # lifts the loop gain where the Nyquist curve must encircle -1 (docs/design.md).
        weight_gain: 30.0          # W_psi gain (ours; Eq. 8 has 200, which does not survive Ts)
        weight_tc_s: 0.01          # W_psi roll-off time constant, s (Eq. 8: 0.01 s + 1)
        weight_zero_rad_s: 4.0     # W_psi low-frequency zero at s = -4 rad/s (ours)
        weight_pole_rad_s: 0.1     # pole at s = +0.1 rad/s (right half plane, on purpose)
        # ncfsyn answers the plant's zero at s = 0 with a real pole/zero pair near the origin
        # (pole -5e-4, zero +5.4e-3 rad/s). The right-half-plane zero flips the controller's DC
        # sign, and with it the sign of the velocity loop's plant: the Eq. (15) PI then has a slow
        # unstable mode (+0.0055 rad/s). reflect: move that zero to -5.4e-3 (|K(jw)| unchanged at
        # every frequency); remove: drop the pair; keep: as ncfsyn gives it (docs/design.md).
        origin_pair: reflect       # keep | reflect | remove the controller's pair near s = 0
        origin_pair_rad_s: 0.02    # |s| below which a controller pole/zero counts as that pair, rad/s
      steering:
        weight_gain: 10.0          # W_phi of Eq. (30): 10/(0.01 s + 1)
        weight_tc_s: 0.01          # W_phi roll-off time constant, s (Eq. 30: 0.01 s + 1)
        weight_zero_rad_s: 0.0     # no low-frequency factor: Eq. (30)'s form (zero = pole = 0)
        weight_pole_rad_s: 0.0     # no low-frequency factor: Eq. (30)'s form, rad/s
        origin_pair: keep          # keep | reflect | remove the controller's pair near s = 0
        origin_pair_rad_s: 0.0     # |s| below which a pole/zero counts as that pair, rad/s
      # Outer loops the robot runs (delivered; docs/simulation.md "Results", docs/design.md).
      # The paper's Eq. (15)/(19) gains were tuned for the paper's balance loop; over ours the
      # Eq. (15) velocity loop has a damping ratio of about 0.2 (speed overshoot ~80 %, stops
      # take metres). These meet the walk-assist/go-to behaviour and settle all 1331 plants,
      # together with config/control.yaml's 0.2 s speed low-pass and 0.15 s tracking time
      # (cascade.velocity) and the momentum speed the velocity loop regulates
      # (cascade.momentum_lever_m).
      velocity:
        kp: 0.16                   # C_v = 0.16 + 0.1/s (delivered)
        ki: 0.1                    # integral gain of C_v = kp + ki/s, 1/s (delivered)
      position:
        kp: 0.5                    # C_p = 0.5 (delivered)
      # The paper's printed outer loops, selectable (`twip sim|sweep --paper-outer-loops`) and
      # reported by `twip design` next to the delivered ones (the paper has no speed low-pass).
      paper_outer_loops:
        velocity:
          kp: 0.0335               # C_v = 0.0335 (s + 1)/s, Eq. (15): kp = 0.0335, ki = 0.0335 1/s
          ki: 0.0335               # integral gain, 1/s: Eq. (15), 0.0335 (s + 1)/s
        position:
          kp: 0.09                 # C_p = 0.09, Eq. (19)
      sweep:
        # Section 3: f_bw in [0, 3] Nms/rad, l in [0.2, 0.4] m, M in [13, 15] kg, ten sections each
        f_bw: [0.0, 3.0]
        l: [0.2, 0.4]
        M: [13.0, 15.0]
        sections: 10
