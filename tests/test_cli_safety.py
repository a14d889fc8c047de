"""`twip safety`: the supervisor's state and requests from the command line.

A real supervisor process under sim time, this test's operator feeding it one sample after
another (tests/supervisor_operator.py), and `twip safety` as its own process over real DDS: it
calls the service, waits for the decision that carried the request out and prints it.
"""
import signal
import subprocess
import sys
import threading
import time

import pytest

from supervisor_operator import supervisor_and_operator
from twip_bringup import cmd_safety

TWIP = [sys.executable, "-m", "twip_bringup.cli", "safety"]


def _twip(op, *args):
    """`twip safety ARGS` while the operator keeps the samples coming."""
    p = subprocess.Popen([*TWIP, *args, "--timeout", "20"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    while p.poll() is None:
        op.step()
    out, err = p.communicate(timeout=30)
    return p.returncode, out, err


def test_state_and_requests_print_their_outcome():
    with supervisor_and_operator() as op:
        # no samples flowing: no decision to show, said so
        out = subprocess.run([*TWIP, "--timeout", "0.5"], capture_output=True, text=True,
                             timeout=60)
        assert out.returncode == 1, out
        assert "no decision on /safety/state within --timeout 0.5 s" in out.stderr
        # --follow beside the requests below, stopped by Ctrl-C at the end
        follow = subprocess.Popen([*TWIP, "--follow", "--timeout", "20"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines = []
        reader = threading.Thread(target=lambda: lines.extend(follow.stdout), daemon=True)
        reader.start()
        try:
            t0 = time.monotonic()
            while len(lines) < 3:  # its first decision (the state block) before any request
                assert follow.poll() is None and time.monotonic() - t0 < 30, "no --follow"
                op.step()
            rc, out, err = _twip(op, "arm")
            assert (rc, out.strip().split(" (sample")[0]) == \
                (0, "arm: idle -> armed: arm request"), (out, err)
            op.run(6)  # upright: engages after 5 samples
            rc, out, err = _twip(op, "estop")
            assert rc == 0 and "estop: balancing -> protective_stop: e-stop" in out, (out, err)
            rc, out, err = _twip(op, "reset")
            assert rc == 1 and "reset: reset refused: e-stop still asserted" in out, (out, err)
            t0 = time.monotonic()
            while not any("reset refused" in ln for ln in lines):  # --follow saw it too
                assert time.monotonic() - t0 < 30, "".join(lines)
                op.step()
            follow.send_signal(signal.SIGINT)
            follow.wait(timeout=30)
            # the latch released: the stop stays until a reset, which is then carried out
            rc, out, err = _twip(op, "release-estop")
            assert rc == 0 and out.startswith(
                "release-estop: the service latch released; state protective_stop until a "
                "reset"), (out, err)
            rc, out, err = _twip(op, "reset")
            assert rc == 0 and "reset: protective_stop -> holding: reset: fault cleared, holding " \
                "position" in out, (out, err)
        finally:
            if follow.poll() is None:
                follow.kill()
                follow.wait()
            reader.join(timeout=10)
    out = "".join(lines)
    assert follow.returncode == 130, (out, follow.stderr.read())
    lines = out.splitlines()  # the decision it found first (`twip safety state`), then events
    assert lines[0].startswith("state: idle (motors off, outer loops off)"), out
    assert "e-stop released" in lines[1] and lines[2].startswith("walk command: 0.000 m/s"), out
    events = [ln.split(": ", 1)[1] for ln in lines[3:]]
    assert events == ["idle -> armed: arm request",
                      "armed -> balancing: upright within engage_angle_deg 5 for 5 samples",
                      "balancing -> protective_stop: e-stop: controlled stop, balancing",
                      "reset refused: e-stop still asserted"], out


def test_follow_is_refused_with_a_request():
    out = subprocess.run([*TWIP, "arm", "--follow"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "--follow is for 'state', not 'arm'" in out.stderr


@pytest.mark.parametrize("msg,want", [
    ("arm request queued for the next sample (after sample 41, state now idle); outcome on "
     "/safety/state", 41),
    ("arm request queued for the next sample (after sample -1, state now idle)", -1),
    ("e-stop asserted", None)])
def test_the_answer_names_the_last_decided_sample(msg, want):
    assert cmd_safety.after_sample(msg) == want


def test_outcome_texts():
    d = {"stamp_ns": 25_000_000 * 8, "sample": 8, "state": "armed", "reason": "arm request",
         "transitions": "idle->armed: arm request", "refused": ""}
    assert cmd_safety.outcome("arm", d) == ("arm: idle -> armed: arm request (sample 8, "
                                             "t = 0.200 s)", 0)
    assert cmd_safety.outcome("arm", {**d, "transitions": "", "refused": "arm refused: x"})[1] \
        == 1
    assert cmd_safety.outcome("reset", {**d, "transitions": ""})[0].startswith(
        "reset: no change; state armed: arm request")
    assert cmd_safety.transition_line(d) == "t = 0.200 s (sample 8): idle -> armed: arm request"
    assert cmd_safety.outcome("release-estop", {**d, "transitions": "",
                                                "state": "protective_stop"})[0].startswith(
        "release-estop: the service latch released; state protective_stop until a reset")
    assert "but /safety/estop still asserts the e-stop; state idle (" in cmd_safety.outcome(
        "release-estop", {**d, "transitions": "", "state": "idle", "estop_topic": True})[0]
    text = cmd_safety.describe({**d, "motors_enabled": True, "outer_loops_enabled": True,
                                "stop_category": 2, "estop_latch": True, "estop_hardware": True,
                                "imu_age_s": 0.025, "encoder_age_s": float("inf")})
    assert "stop category 2" in text and "e-stop asserted: service latch, hardware" in text
    assert "IMU 25 ms, encoders never" in text
