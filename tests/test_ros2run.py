"""`ros2 run` works for the node executables, checked the way ros2run does it.

ros2run (ros2pkg's ``get_executable_path``): ament_index_python finds the package's prefix through
AMENT_PREFIX_PATH, the executables are the files with the X bit in ``<prefix>/lib/<pkg>/``, and
the chosen one is exec'd by its path. Here: every node of the graph is listed, and one of them,
started by that path, shows up in the ROS graph (node-name polling, no fixed sleep).
"""
import os
import signal
import subprocess
import sys
import time

import pytest

from twip_bringup import launcher as L
from twip_bringup.launcher import GRAPH

PACKAGES = ("twip_msgs_py", "twip_control", "twip_sim", "twip_drivers", "twip_bringup")


@pytest.fixture()
def ament_env(monkeypatch):
    paths = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
    if sys.prefix not in paths:
        monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([sys.prefix] + [p for p in paths
                                                                              if p]))
    return dict(os.environ)


def _executables(prefix, pkg):
    """ros2pkg get_executable_paths: regular files with the X bit in <prefix>/lib/<pkg>."""
    d = os.path.join(prefix, "lib", pkg)
    if not os.path.isdir(d):
        return {}
    return {f: os.path.join(d, f) for f in sorted(os.listdir(d))
            if os.path.isfile(os.path.join(d, f)) and os.access(os.path.join(d, f), os.X_OK)}


def test_packages_are_in_the_ament_index_and_list_their_node_executables(ament_env):
    from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes
    found = get_packages_with_prefixes()
    for pkg in PACKAGES:
        assert pkg in found, f"{pkg} is not in the ament index of {ament_env['AMENT_PREFIX_PATH']}"
        assert os.path.isfile(os.path.join(get_package_prefix(pkg), "share", pkg, "package.xml"))
    for spec in GRAPH:
        exes = _executables(get_package_prefix(spec.package), spec.package)
        assert spec.executable in exes, (
            f"{spec.package}/{spec.executable} missing from lib/{spec.package}: {sorted(exes)}"
            " (run `make install`)")


def test_a_node_started_by_its_lib_path_joins_the_ros_graph(ament_env):
    import rclpy
    from ament_index_python.packages import get_package_prefix

    exe = _executables(get_package_prefix("twip_control"), "twip_control")["mixer"]
    proc = subprocess.Popen([exe, "--ros-args", "-r", "__node:=mixer_ros2run"], env=ament_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("ros2run_probe", context=ctx)
        t0 = time.monotonic()
        while "mixer_ros2run" not in node.get_node_names():
            assert proc.poll() is None, f"node exited: {proc.communicate()[0]}"
            assert time.monotonic() - t0 < 30, "node did not appear in the graph within 30 s"
            time.sleep(0.05)
        from twip_msgs_py.contract import topic
        while topic("device_motor_cmd").name not in dict(
                node.get_publisher_names_and_types_by_node("mixer_ros2run", "/")):
            assert time.monotonic() - t0 < 30, "the node's publisher did not appear in 30 s"
            time.sleep(0.05)
    finally:
        rclpy.shutdown(context=ctx)
        os.killpg(proc.pid, signal.SIGINT)
        out = proc.communicate(timeout=20)[0]
    assert L.clean_exit(proc.returncode), out
