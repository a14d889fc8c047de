"""`twip devices emulate | probe`: the serial devices without the ROS graph.

Why: bench work. ``emulate`` runs the BNO055 and MCU emulators on ptys (stable symlinks in
--dir) with a scripted attitude, so a bridge or ``probe`` can be tried without the plant;
``probe`` reads a real (or emulated) BNO055 and MCU through the same backends the bridges use and
prints what they measure and their counters: the bench check of the mounting signs
(docs/protocol.md, "Mounting": lean forward -> pitch and pitch rate positive).
"""
from __future__ import annotations

import json
import math
import os
import sys
import time


def add_parser(sub):
    from twip_bringup import cli_types as T
    p = sub.add_parser("devices", help="emulate the serial devices or probe them (no ROS)")
    dsub = p.add_subparsers(dest="devices_cmd", required=True)
    e = dsub.add_parser("emulate", help="BNO055 + MCU emulators on ptys until Ctrl-C")
    e.add_argument("--dir", type=T.output_dir, default="/tmp/twip-devices",
                   help="folder of the symlinks bno055 and mcu (default %(default)s)")
    e.add_argument("--pitch-deg", type=T.float_in(-90.0, 90.0), default=2.0,
                   help="pitch amplitude, deg, in [-90, 90]")
    e.add_argument("--hz", type=T.nonneg_float, default=0.5,
                   help="pitch sine frequency, Hz, >= 0")
    e.add_argument("--period", type=T.float_in(0.001, 1.0), default=0.025,
                   help="MCU frame period, s, 0.001..1")
    e.add_argument("--duration", type=T.nonneg_float, default=0.0, help="stop after this many s "
                   "(0: until Ctrl-C)")
    e.set_defaults(func=run_emulate)
    q = dsub.add_parser("probe", help="read the devices through the serial backends")
    q.add_argument("--imu", type=T.existing_path, metavar="PORT",
                   help="BNO055 port (e.g. /dev/serial/by-id/...)")
    q.add_argument("--mcu", type=T.existing_path, metavar="PORT", help="MCU port")
    q.add_argument("--samples", type=T.positive_int, default=40,
                   help="control periods to read, >= 1")
    q.add_argument("--rate", type=T.float_in(0.01, 1000.0), default=40.0,
                   help="reads per second, 0.01..1000")
    q.add_argument("--json", action="store_true", help="one JSON object at the end")
    q.set_defaults(func=run_probe)


def run_emulate(args) -> int:
    from twip_drivers.emulators.bno055 import BodyState, Bno055Emulator
    from twip_drivers.emulators.mcu import McuEmulator, McuInputs
    os.makedirs(args.dir, exist_ok=True)
    t0 = time.monotonic()
    amp, w = math.radians(args.pitch_deg), 2 * math.pi * args.hz

    def body():
        t = time.monotonic() - t0
        return BodyState(amp * math.sin(w * t), 0.0, (0.0, amp * w * math.cos(w * t), 0.0))

    def inputs():
        n = int((time.monotonic() - t0) * 100)
        return McuInputs(n % 4096, (4096 - n) % 4096, 0, 0)

    imu = Bno055Emulator(body, link_dir=args.dir).start()
    mcu = McuEmulator(inputs, period=args.period, link_dir=args.dir).start()
    print(f"BNO055 {imu.path} -> {imu.slave_name}\nMCU {mcu.path} -> {mcu.slave_name}",
          flush=True)
    try:
        while not args.duration or time.monotonic() - t0 < args.duration:
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        print(f"MCU frames sent {mcu.frames_sent}, commands received {len(mcu.commands)}; "
              f"BNO055 reads {imu.reads}", flush=True)
        imu.stop()
        mcu.stop()
    return 0


def run_probe(args) -> int:
    from twip_drivers.cores._params import DeviceParamError
    from twip_drivers.serial.factory import imu_backend_from_params, mcu_backend_from_params
    if not args.imu and not args.mcu:
        print("twip devices probe: give --imu PORT and/or --mcu PORT", file=sys.stderr)
        return 2
    try:
        imu = imu_backend_from_params({"port": args.imu}) if args.imu else None
        mcu = mcu_backend_from_params({"port": args.mcu}) if args.mcu else None
    except DeviceParamError as e:
        print(f"twip devices probe: {e}", file=sys.stderr)
        return 2
    got = {"imu": 0, "mcu": 0}
    last = {}
    try:
        for _ in range(args.samples):
            t = time.monotonic()
            if imu is not None:
                r = imu.read()
                if r is not None:
                    got["imu"] += 1
                    last["imu"] = {"pitch_deg": math.degrees(r.pitch),
                                   "yaw_deg": math.degrees(r.yaw),
                                   "rates_dps": [math.degrees(x) for x in r.rates]}
            if mcu is not None:
                m = mcu.read()
                if m is not None:
                    got["mcu"] += 1
                    last["mcu"] = {"enc": [m.enc_left, m.enc_right],
                                   "fsr": [m.fsr_left, m.fsr_right],
                                   "motors_enabled": m.motors_enabled, "estop": m.estop,
                                   "watchdog_tripped": m.watchdog_tripped}
            if not args.json and last:
                print(" ".join(f"{k}: {v}" for k, v in last.items()), flush=True)
            time.sleep(max(0.0, 1.0 / args.rate - (time.monotonic() - t)))
    finally:
        report = {"samples": got, "last": last,
                  "imu_counters": imu.counters() if imu else None,
                  "mcu_counters": mcu.counters() if mcu else None}
        for b in (imu, mcu):
            if b is not None:
                b.close()
    print(json.dumps(report) if args.json else f"samples read: {got}")
    ok = (imu is None or got["imu"] > 0) and (mcu is None or got["mcu"] > 0)
    if not ok:
        for k, port, b in (("imu", args.imu, imu), ("mcu", args.mcu, mcu)):
            if b is not None and not got[k]:
                why = getattr(getattr(b, "link", None), "last_error", "") or "no answer"
                print(f"twip devices probe: no sample from --{k} {port} ({why})",
                      file=sys.stderr)
    return 0 if ok else 1
