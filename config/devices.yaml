# Serial device bridges and the device emulator (twip_drivers/nodes/{imu,mcu}_bridge.py,
# device_emulator.py), ROS 2 parameter-file format. Protocols and the meaning of every serial.*
# key: docs/protocol.md; the data flow of the emulated-device graph: docs/devices.md.
# On the robot, point serial.port at the udev stable paths (/dev/serial/by-id/usb-...); the
# defaults below are the device emulator's symlinks (link_dir), which survive unplug/replug.
imu_bridge:
  ros__parameters:
    serial:
      port: /tmp/twip-devices/bno055
      baudrate: 115200             # BNO055 UART, section 4.7: 115200 8N1
      response_timeout_s: 0.01     # per attempt; the 44-byte sample answer takes 3.8 ms
      retries: 2
      read_budget_s: 0.015         # all attempts of one sample: 60 % of the 25 ms period
      max_timeouts: 3              # periods without any answer before the port is reopened
      reopen_interval_s: 0.2
      configure_retry_interval_s: 0.5
      mode: NDOF                   # NDOF | IMU (no magnetometer: relative heading, no jumps)
      gyro_axes: ["+y", "-x", "+z"]   # base_link rates from sensor axes (docs/protocol.md)
      pitch_source: pitch
      pitch_sign: -1
      yaw_sign: -1
mcu_bridge:
  ros__parameters:
    serial:
      port: /tmp/twip-devices/mcu
      baudrate: 115200             # native USB on the Due ignores it
      reopen_interval_s: 0.2
      max_silence_s: 0.25          # no valid frame for this long: drop and reopen the port
    watchdog_timeout_s: 0.1        # no fresh motor command within this: zero voltage (issue 6)
    poll_period_s: 0.002           # wall time between non-blocking reads of the port
    stamp_source: clock            # clock: stamp = the control period at arrival (robot; a second
                                   # frame in that period is held for the next, cores/stamps.py);
                                   # mcu_time: the frame's MCU time (device_emulator, sim time)
device_emulator:
  ros__parameters:
    link_dir: /tmp/twip-devices    # the emulated devices' stable symlinks: bno055, mcu
    firmware_watchdog_s: 0.1       # the emulated MCU zeroes its outputs without commands
    imu_hold_s: 0.005              # a sample read waits at most this long for the plant's
                                   # reading of the current sample (docs/devices.md)
    fault_garbage_bytes: 48        # bytes one ~/fault/*_garbage call injects (seeded)
    fault_corrupt_frames: 3        # frames one ~/fault/mcu_corrupt call corrupts
    seed: 0
