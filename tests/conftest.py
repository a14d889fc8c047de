"""Test-wide environment.

- DDS discovery stays on localhost; the tests run on their own ROS domain, derived from the pid
  so that concurrent test runs on one machine do not see each other ($TWIP_TEST_DOMAIN_ID
  overrides it).
- The tests exercise the source tree: the package folders go first on sys.path and PYTHONPATH,
  so node processes started by tests run the same code as the in-process tests.
"""
import os
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ["twip_msgs_py", "twip_control", "twip_sim", "twip_drivers", "twip_bringup"]

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = os.environ.get(
    "TWIP_TEST_DISCOVERY_RANGE", "LOCALHOST")
# 10..49: clear of 0 (the default) and of 50..99, which developers use for runs by hand
os.environ["ROS_DOMAIN_ID"] = os.environ.get("TWIP_TEST_DOMAIN_ID", str(10 + os.getpid() % 40))
os.environ.setdefault("MPLBACKEND", "Agg")
# one BLAS thread, as twip launch and the Makefile set it (docs/running.md, "Suite time")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ["TWIP_CONFIG_DIR"] = str(ROOT / "config")

_src = [str(ROOT / p) for p in PACKAGES]
for p in reversed(_src):
    if p not in sys.path:
        sys.path.insert(0, p)
os.environ["PYTHONPATH"] = os.pathsep.join(_src + [os.environ.get("PYTHONPATH", "")]).rstrip(
    os.pathsep)


def pytest_sessionstart(session):
    """Byte-compile the source packages once: the tests start hundreds of node processes that
    import them from the source tree, and where PYTHONDONTWRITEBYTECODE is set (this machine's
    environment) each of them would compile every module it imports again (0.35 s of CPU for
    all of them). compileall writes the caches whatever that variable says; Python checks each
    against its source's mtime and size, so an edited file is compiled afresh."""
    import compileall
    import re
    for p in _src:  # not the setuptools build/ copies
        compileall.compile_dir(p, quiet=1, workers=1, rx=re.compile(r"[/\\]build[/\\]"))


def pytest_sessionfinish(session, exitstatus):
    """Tests SIGKILL rclpy processes (faults, bag recovery); each leaves a Fast DDS segment in
    /dev/shm. Remove those (only segments no living process holds; twip_bringup.shm_clean)."""
    from twip_bringup.shm_clean import clean_zombies
    try:
        res = clean_zombies()
    except Exception as e:  # the run's verdict stands; say why /dev/shm was not cleaned
        msg = f"/dev/shm not cleaned: {e}"
    else:
        msg = ("/dev/shm: no fastdds tool to clean it" if res is None else
               f"/dev/shm: removed {res.segments} zombie Fast DDS segments, {res.ports} ports")
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(msg)
