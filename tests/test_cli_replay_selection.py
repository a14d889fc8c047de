"""`twip replay --topics`: a selection that holds no message is an error (exit 1, said), not
"0 messages" and success; a topic is named by its contract key, its topic name or that name
without the slash, and an unknown one is refused listing names and keys; `twip topics` shows
the keys --topics takes. Bags: real MCAP files from the project's writer; replay runs as the
real CLI process (the refusals never start a ROS node)."""
import subprocess

import pytest
from rclpy.serialization import serialize_message

from bag_procs import PY
from twip_bringup.bag import metadata as md
from twip_bringup.bag.writer import BagWriter
from twip_bringup.cli import main
from twip_bringup.cmd_replay import _resolve
from twip_msgs_py import contract
from twip_msgs_py import convert as cv
from twip_msgs_py.qos import qos_profile


@pytest.fixture
def bag(tmp_path):
    """/sim/hands/left with 5 messages, /sim/hands/right and /goal_pose registered, empty (what
    a recorder writes for a topic nobody published on)."""
    path = tmp_path / "run" / "bag"
    with BagWriter(path) as w:
        for k in ("hands_left", "hands_right", "goal"):
            t = contract.topic(k)
            w.add_topic(t.name, t.msg_type, [md.qos_dict(qos_profile(t))])
        for i in range(5):
            ns = i * 25_000_000
            w.write(contract.topic("hands_left").name,
                    serialize_message(cv.force_to_msg("hands_left", ns, 1.0)), ns)
    return path


def _replay(bag, *args):
    return subprocess.run([PY, "-m", "twip_bringup.cli", "replay", str(bag), *args],
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("topics", [["hands_right"], ["/sim/hands/right", "goal_pose"]])
def test_a_selection_without_messages_is_an_error(bag, topics):
    out = _replay(bag, "--topics", *topics)
    assert out.returncode == 1, out.stderr
    assert f"twip replay: error: --topics {' '.join(topics)} (" in out.stderr, out.stderr
    assert "no message to replay" in out.stderr and "/sim/hands/right: 0 recorded" in \
        out.stderr and "nothing was published" in out.stderr, out.stderr
    assert "0 messages on" not in out.stderr


def test_topic_names_keys_and_names_without_slash_resolve_alike(bag):
    topics = {t: "" for t in ("/sim/hands/left", "/sim/hands/right", "/goal_pose")}
    assert _resolve(topics, ["goal_pose"]) == ["/goal_pose"]
    assert _resolve(topics, ["goal", "/goal_pose", "goal_pose"]) == ["/goal_pose"]
    assert _resolve(topics, ["hands_left", "sim/hands/right"]) == \
        ["/sim/hands/left", "/sim/hands/right"]
    with pytest.raises(ValueError) as e:
        _resolve(topics, ["nope"])
    assert "'nope' is not in the bag" in str(e.value)
    assert "/goal_pose (goal)" in str(e.value) and "/sim/hands/left (hands_left)" in str(e.value)


def test_an_unknown_topic_is_refused_listing_names_and_keys(bag):
    out = _replay(bag, "--topics", "nope")
    assert out.returncode == 2, out.stderr
    assert "'nope' is not in the bag" in out.stderr and "/goal_pose (goal)" in out.stderr


def test_a_partly_empty_selection_replays_and_warns_about_the_empty_topic(bag):
    out = _replay(bag, "--topics", "sim/hands/left", "hands_right", "--rate", "10")
    assert out.returncode == 0, out.stderr
    assert "warning: /sim/hands/right: no message in the bag" in out.stderr, out.stderr
    assert "5 messages on 2 topics" in out.stderr, out.stderr


def test_topics_lists_the_contract_keys_replay_takes(capsys):
    assert main(["topics"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for key, t in contract.TOPICS.items():
        assert any(ln.split()[:2] == [key, t.name] for ln in lines), (key, lines)
    assert main(["topics", "--markdown"]) == 0
    assert capsys.readouterr().out == contract.markdown_table()  # docs/topics.md's source
