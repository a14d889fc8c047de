"""What the recorder lost (metadata.yaml custom_data, twip_bringup.nodes.recorder) is shown where
a user looks: `twip bag info` and the `twip launch` summary print "recorder: lost N of M
messages (per topic ...)". Bags written in-process by the recorder's own BagWriter; no graph."""
import json
import shutil

from rclpy.serialization import serialize_message

from twip_bringup import cmd_launch
from twip_bringup.bag.writer import BagWriter
from twip_bringup.cli import main
from twip_msgs_py import contract
from twip_msgs_py import convert as cv

# the keys and encoding of twip_bringup.nodes.recorder.Recorder._update_custom_data
LOSS = {"twip.recorder.received": "10", "twip.recorder.lost": "7",
        "twip.recorder.lost_by_topic": json.dumps({"/imu/data": 2, "/diagnostics": 5})}


def _bag(bag_dir, custom):
    t = contract.topic("imu")
    with BagWriter(bag_dir, custom_data=custom) as w:
        w.add_topic(t.name, t.msg_type, [])
        for i in range(10):
            ns = i * 25_000_000
            w.write(t.name, serialize_message(cv.imu_to_msg(ns, (0.0, 0.0, 0.0, 1.0),
                                                            (0.0, 0.0, 0.0))), ns)
    return bag_dir


def _info(path, capsys):
    rc = main(["bag", "info", str(path)])
    return rc, capsys.readouterr().out


def test_bag_info_shows_what_the_recorder_lost(tmp_path, capsys):
    bag = _bag(tmp_path / "run" / "bag", LOSS)
    want = "recorder: lost 7 of 17 messages (per topic: /diagnostics 5, /imu/data 2)"
    rc, out = _info(tmp_path / "run", capsys)
    assert rc == 0 and want in out, out
    # a bare .mcap (no metadata.yaml beside it): from the MCAP's rosbag2 record
    lone = tmp_path / "lone.mcap"
    shutil.copyfile(next(bag.glob("*.mcap")), lone)
    rc, out = _info(lone, capsys)
    assert rc == 0 and want in out, out


def test_bag_info_says_nothing_was_lost_and_when_there_are_no_counts(tmp_path, capsys):
    _bag(tmp_path / "clean", {"twip.recorder.received": "10", "twip.recorder.lost": "0",
                              "twip.recorder.lost_by_topic": "{}"})
    rc, out = _info(tmp_path / "clean", capsys)
    assert rc == 0 and "recorder: lost 0 of 10 messages\n" in out, out
    _bag(tmp_path / "other", {})
    rc, out = _info(tmp_path / "other", capsys)
    assert rc == 0 and "recorder: no loss counts in the bag" in out, out


def test_the_launch_summary_line_reads_the_run_bag(tmp_path):
    bag = _bag(tmp_path / "run" / "bag", LOSS)
    assert cmd_launch._bag_loss(bag) == \
        "recorder: lost 7 of 17 messages (per topic: /diagnostics 5, /imu/data 2)"
    assert cmd_launch._bag_loss(tmp_path / "none") == ""
