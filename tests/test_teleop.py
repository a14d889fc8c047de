"""`twip teleop` through a real pseudo-terminal, checked by a real DDS subscriber process.

Keys are written to the pty master exactly as a terminal (or tmux) sends them, including both
arrow-key encodings, and sent through a real tmux pane (`tmux send-keys`); a separate
subscriber process reports the forces that arrive.
"""
import os
import re
import subprocess
import time

import numpy as np
import pytest

from bag_procs import HERE, PY, JsonLines, drain_pty, wait_for
from twip_bringup.cmd_teleop import HandForces, decode_keys


def test_key_decoding_and_force_rules():
    assert decode_keys("w\x1b[D\x1bOCq") == (["up", "left", "right", "quit"], "")
    assert decode_keys("eer") == (["estop", "estop", "estop_release"], "")
    acts, rest = decode_keys("s\x1b[")  # arrow cut between two reads
    assert acts == ["down"] and rest == "\x1b["
    assert decode_keys(rest + "A") == (["up"], "")
    h = HandForces(step=2.0, max_force=5.0)
    for a in ["up", "up", "left"]:
        h.apply(a)
    assert (h.left, h.right) == (3.0, 5.0)
    h.apply("up")  # would make F_r 7 N > 5 N: refused
    assert (h.left, h.right) == (3.0, 5.0)
    h.apply("release")
    assert (h.left, h.right) == (0.0, 0.0)
    with pytest.raises(ValueError, match="step"):
        HandForces(step=0)


@pytest.fixture
def listener():
    lis = JsonLines([PY, str(HERE / "hands_listener.py"), "--topics", "hands_left", "hands_right",
                     "estop"])
    wait_for(lambda: lis.snapshot(), what="listener ready")
    yield lis
    lis.stop()


def test_teleop_in_a_pty_drives_the_hand_topics(listener):
    master, slave = os.openpty()
    proc = subprocess.Popen([PY, "-m", "twip_bringup.cli", "teleop", "--rate", "50",
                             "--step", "2"], stdin=slave, stdout=slave, stderr=slave,
                            start_new_session=True, env={**os.environ, "TERM": "screen"})
    os.close(slave)
    screen = []
    drain_pty(master, screen)

    def forces():
        lf, rf = listener.latest("hands_left"), listener.latest("hands_right")
        return (lf["f"], rf["f"]) if lf and rf else None

    def expect(fl, fr, what):
        wait_for(lambda: forces() == (fl, fr), timeout=15, what=f"{what}: ({fl}, {fr}), "
                 f"last {forces()}")

    try:
        expect(0.0, 0.0, "teleop streaming")
        os.write(master, b"www")
        expect(6.0, 6.0, "push")
        os.write(master, b"\x1b[D")  # left arrow (normal mode): F_r - F_l = +2
        expect(5.0, 7.0, "left")
        os.write(master, b"\x1bOC\x1bOC")  # right arrow twice (application mode, tmux)
        expect(7.0, 5.0, "right")
        n0 = len(listener.snapshot())
        wait_for(lambda: len(listener.snapshot()) > n0 + 60, what="steady stream")
        os.write(master, b" ")
        expect(0.0, 0.0, "let go")
        os.write(master, b"s")
        expect(-2.0, -2.0, "pull")

        def estops():
            return [it["data"] for it in listener.snapshot() if it.get("key") == "estop"]
        assert estops() == []  # nothing while released, not even at the steady rate
        os.write(master, b"ee")  # held (auto-repeat): asserted, stays asserted
        # the level again at the steady rate while asserted: a supervisor that (re)starts or
        # matches late hears it (the topic is volatile; published once, it never did)
        wait_for(lambda: len(estops()) >= 3, what=f"the e-stop asserted, got {estops()}")
        assert set(estops()) == {True}
        os.write(master, b"rr")
        wait_for(lambda: estops()[-1] is False, what=f"the e-stop released, got {estops()}")
        n = len(estops())
        time.sleep(0.3)  # a release is published once: no level after it
        assert estops()[n - 1:] == [False] and estops().count(False) == 1
        os.write(master, b"q")
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    wait_for(lambda: forces() == (0.0, 0.0), what="final let-go")
    # the status line showed the forces
    text = "".join(screen)
    assert re.search(r"F_l\s+\+7\.0 N\s+F_r\s+\+5\.0 N", text), text[-400:]
    assert "E-STOP  [arrows" in text, text[-400:]
    # a steady rate: stamps of the left hand 20 ms apart while keys were pressed
    st = np.array([it["stamp"] for it in listener.snapshot() if it.get("key") == "hands_left"])
    dt = np.diff(st) / 1e6
    assert len(dt) > 30
    assert 17.0 < float(np.median(dt)) < 23.0, np.median(dt)


def test_teleop_refuses_a_pipe():
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "teleop"], stdin=subprocess.PIPE,
                         capture_output=True, text=True, timeout=20)
    assert out.returncode == 2 and "not a terminal" in out.stderr


def test_teleop_under_tmux(listener, tmp_path):
    """The same keys through a real tmux pane (tmux encodes the arrows itself)."""
    import shlex
    import shutil
    if shutil.which("tmux") is None:
        pytest.skip("tmux not installed")
    sock = f"twip_test_{os.getpid()}"
    tmux = ["tmux", "-L", sock, "-f", "/dev/null"]
    cmd = " ".join(shlex.quote(a) for a in [PY, "-m", "twip_bringup.cli", "teleop", "--rate",
                                            "50", "--step", "2"])
    subprocess.run(tmux + ["new-session", "-d", "-s", "t", "-x", "120", "-y", "10", cmd],
                   check=True, timeout=10, env={**os.environ, "TERM": "xterm"})
    try:
        def forces():
            lf, rf = listener.latest("hands_left"), listener.latest("hands_right")
            return (lf["f"], rf["f"]) if lf and rf else None

        wait_for(lambda: forces() == (0.0, 0.0), timeout=15, what="teleop in tmux streaming")
        subprocess.run(tmux + ["send-keys", "-t", "t", "Up", "Up", "Right"], check=True,
                       timeout=10)
        wait_for(lambda: forces() == (5.0, 3.0), timeout=10, what=f"(5, 3), last {forces()}")
        pane = subprocess.run(tmux + ["capture-pane", "-p", "-t", "t"], capture_output=True,
                              text=True, timeout=10).stdout
        assert re.search(r"F_l\s+\+5\.0 N\s+F_r\s+\+3\.0 N", pane), pane
        subprocess.run(tmux + ["send-keys", "-t", "t", "q"], check=True, timeout=10)
        wait_for(lambda: forces() == (0.0, 0.0), what="let go on quit")
    finally:
        subprocess.run(tmux + ["kill-server"], capture_output=True, timeout=10)
