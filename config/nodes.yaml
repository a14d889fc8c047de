# Parameters of the node shells (twip_msgs_py.node_tools and the nodes/ modules), ROS 2
# parameter-file format. The cores' parameters live in control.yaml, design.yaml and sim.yaml;
# `twip launch` passes all four files to every node (as the launch file does).
/**:
  ros__parameters:
    max_age: 0.1             # s (sim time): older inputs are rejected as stale (4 periods)
    max_future: 0.05         # s: /clock travels apart from the data, so a stamp may lead a little
    deadline: 0.02           # s wall: first input of a sample -> output; longer = missed deadline
    diagnostics_period: 1.0  # s between /diagnostics messages (sim time; the recorder: wall time)
    stall_gap: 0.075         # s wall without any callback = a stall of the node itself: input
                             # timeouts restart at its end (queued inputs come first)
    recorder_node: ""        # a recorder that must match every contract topic a node publishes
                             # before it reports ready (twip launch --record sets "recorder")
imu_driver:
  ros__parameters:
    backend: sim             # sim: readings from plant_sim on /device/imu
encoder_driver:
  ros__parameters:
    backend: sim
    rate_from_stamps: false  # true with mcu_bridge stamp_source: mcu_time (stamps = MCU sample
                             # times: a frame lost on the link is counted in the wheel rate)
force_driver:
  ros__parameters:
    backend: sim
plant_sim:
  ros__parameters:
    scenario: walk_assist    # walk_assist | position_hold | goto | interactive | balance | velocity | push
    mode: lockstep           # lockstep | realtime
    seed: 0
    duration_s: 0.0          # 0: the scenario's own length
    step_deadline: 1.0       # s wall a lockstep sample waits for its motor command
    realtime_factor: 1.0
    realtime_delay: arrival  # realtime: a command acts when it arrived (fixed: at actuation_delay_s)
    scenario_balance_point: true
    hands_timeout: 0.5       # s wall: interactive hand forces older than this read 0 N
    ready_timeout: 60.0
    min_subscribers: 1
    record_path: ""
    wait_for: "imu_driver,encoder_driver,force_driver,handrail_intent,cascade,steering,mixer,safety_supervisor"
    command_timeout_s: 0.1   # sim s: the MCU watchdog re-applies the last motor command only
                             # while it is younger than this, then 0 V (issue 6: 100 ms)
    faults: ""               # fault injection (twip_sim.faults): JSON list or a .json/.yaml path
cascade:
  ros__parameters:
    encoder_timeout_s: 0.05  # wall s: an IMU sample whose wheel angles are not in by then runs
                             # with the speed carried on by the pitch (stale encoders:
                             # controlled stop); later samples do not wait for them again
                             # until a wheel sample comes
