"""A killed recorder loses at most its last second and its bag is recoverable.

1. A real recorder process is SIGKILLed while a real publisher streams; the footer-less bag is
   refused by rosbags, ``twip bag reindex`` repairs it, and then rosbags reads a gap-free prefix
   of the stream that ends less than 1 s before the kill.
2. Truncating a complete bag anywhere leaves a prefix that reindex turns into a valid bag
   holding a prefix of the original messages (pure file test, no ROS).
3. The readers (`twip bag info`, `analyze`, `replay`) read a recovered copy of a truncated bag
   and leave the bag's files as they were; only `twip bag reindex` repairs in place.
"""
import hashlib
import os
import shutil
import signal
import subprocess
import time

import pytest
import yaml
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError
from rosbags.typesys import Stores, get_typestore

from bag_procs import HERE, PY, record_synthetic, start_recorder, stop, wait_for
from twip_bringup.bag import reindex
from twip_bringup.bag.reader import BagReader
from twip_msgs_py import contract

TS = get_typestore(Stores.ROS2_JAZZY)


def _count(bag) -> int:
    try:
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())
        return meta["rosbag2_bagfile_information"]["message_count"]
    except (FileNotFoundError, TypeError, KeyError, yaml.YAMLError):
        return 0


def test_sigkill_loses_at_most_the_last_second(tmp_path):
    bag = tmp_path / "killed"
    rec = start_recorder(bag, "flush_period_s:=0.5")
    pub = subprocess.Popen([PY, str(HERE / "bag_synth_pub.py"), "--out", str(tmp_path / "a.npz"),
                            "--forever", "--rate", "200"], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        # metadata.yaml is kept current while recording: wait until ~1.5 s of data is synced
        wait_for(lambda: _count(bag) > 1.5 * 200 * 9, timeout=30, what="synced messages")
        time.sleep(0.3)  # kill at an arbitrary point between syncs, not right after one
        t_kill = time.time_ns()
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        stop(pub)
        stop(rec)
    assert rec.returncode == -signal.SIGKILL
    path = reindex.mcap_path(bag)
    assert not reindex.is_complete(path)
    with pytest.raises(ReaderError):
        with Reader(bag) as r:
            list(r.messages())

    out = subprocess.run([PY, "-m", "twip_bringup.cli", "bag", "reindex", str(bag)],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    assert "recovered" in out.stdout
    assert reindex.is_complete(path)

    hands = contract.topic("hands_left").name  # reliable: nothing may be missing in the prefix
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == hands]
        stamps, last_log = [], 0
        for c, t, raw in r.messages(conns):
            m = TS.deserialize_cdr(raw, c.msgtype)
            stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
            last_log = max(last_log, t)
        total = sum(1 for _ in r.messages())
        assert total == r.message_count
        assert {c.topic for c in r.connections} == {t.name for t in contract.TOPICS.values()}
    ts_ns = int(1e9 / contract.CONTROL_RATE_HZ)
    assert len(stamps) > 200
    k0 = stamps[0] // ts_ns  # (a reader matched after the first write misses it)
    assert k0 <= 3 and stamps == [(k0 + k) * ts_ns for k in range(len(stamps))], \
        "gap in the recovered prefix"
    lost_s = (t_kill - last_log) / 1e9
    print(f"SIGKILL: recovered {len(stamps)} samples, lost the last {lost_s:.3f} s")
    assert 0 <= lost_s < 1.0, f"lost the last {lost_s:.3f} s"


@pytest.fixture(scope="module")
def complete_bag(tmp_path_factory):
    bag, _ = record_synthetic(tmp_path_factory.mktemp("trunc"), samples=240, rate=300.0,
                              params=["flush_period_s:=0.05"])  # many chunks
    return bag


def _file_order(bag):
    """(topic, log_time, data) in file order (the recorder writes in callback order, which is
    not strictly log-time order across topics); ``bag``: a bag folder or an .mcap file."""
    from mcap.reader import make_reader
    with open(reindex.mcap_path(bag), "rb") as f:
        return [(c.topic, m.log_time, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def _truncated_copy(bag, work, frac):
    """A copy of ``bag`` in ``work`` whose .mcap is cut to ``frac`` of its size (a killed
    recorder's torn tail); returns the .mcap's path."""
    shutil.copytree(bag, work)
    path = reindex.mcap_path(work)
    with open(path, "r+b") as f:
        f.truncate(int(path.stat().st_size * frac))
    return path


def test_truncated_anywhere_recovers_a_prefix(complete_bag, tmp_path):
    full = _file_order(complete_bag)
    with Reader(complete_bag) as r:
        assert sorted(full) == sorted((c.topic, t, bytes(raw)) for c, t, raw in r.messages())
    size = reindex.mcap_path(complete_bag).stat().st_size
    counts = []
    for frac in (0.02, 0.37, 0.81, 0.999):
        work = tmp_path / f"cut{int(frac * 1000)}"
        shutil.copytree(complete_bag, work)
        path = reindex.mcap_path(work)
        with open(path, "r+b") as f:
            f.truncate(int(size * frac))
        before = _files(work)
        r = BagReader(work, quiet=True)  # the reader reads a recovered copy
        assert r.report is not None and not r.report.was_complete
        assert r.path != path and _files(work) == before  # the bag itself is untouched
        got = _file_order(r.path)
        assert got == full[:len(got)], frac
        assert sum(r.counts.values()) == len(got)
        rep = reindex.reindex(work)  # what `twip bag reindex` does: the repair in place
        assert not rep.was_complete and rep.messages == len(got)
        assert _file_order(work) == got
        with Reader(work) as rr:  # and rosbags reads the repaired bag
            assert len(rr.connections) == len(contract.TOPICS)
            assert sorted((c.topic, t, bytes(raw)) for c, t, raw in rr.messages()) == \
                sorted(got)
        counts.append(len(got))
    assert counts == sorted(counts) and counts[-1] > counts[1] > 0, counts
    # a complete bag is left alone
    before = reindex.mcap_path(complete_bag).read_bytes()
    assert reindex.reindex(complete_bag).was_complete
    assert reindex.mcap_path(complete_bag).read_bytes() == before


def _files(d) -> dict:
    """{relative path: md5} of every file under ``d``."""
    return {str(p.relative_to(d)): hashlib.md5(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def test_readers_leave_a_truncated_bag_as_it_is_reindex_repairs_it(complete_bag, tmp_path):
    """`bag info`, `analyze` and `replay` of a footer-less bag say they read a recovered copy
    and modify no file (the reviewer's case: info rewrote the .mcap and wrote metadata.yaml);
    `twip bag reindex` then repairs it in place."""
    work = tmp_path / "cut"
    shutil.copytree(complete_bag, work)
    os.remove(work / "metadata.yaml")  # a bag folder whose metadata.yaml was lost too
    path = reindex.mcap_path(work)
    with open(path, "r+b") as f:
        f.truncate(int(path.stat().st_size * 0.6))
    before = _files(work)
    for argv in (["bag", "info", work], ["analyze", work, "--source", "truth"],
                 ["replay", work, "--topics", "hands_left", "--rate", "20"]):
        out = subprocess.run([PY, "-m", "twip_bringup.cli", *map(str, argv)],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, (argv, out.stderr)
        assert f"twip: {work}: no footer (recorder killed?): reading a recovered copy" in \
            out.stderr and "the bag is not modified" in out.stderr, (argv, out.stderr)
        assert _files(work) == before, argv
    assert f"file:      {path}\nread from: " in subprocess.run(
        [PY, "-m", "twip_bringup.cli", "bag", "info", str(work)], capture_output=True,
        text=True, timeout=60).stdout
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "bag", "reindex", str(work)],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and "recovered" in out.stdout, out.stderr
    assert reindex.is_complete(path) and (work / "metadata.yaml").is_file()


def test_a_bag_in_recording_is_never_rewritten(tmp_path):
    """reindex refuses a bag whose recorder runs; readers use a recovered snapshot copy."""
    bag = tmp_path / "live"
    rec = start_recorder(bag, "flush_period_s:=0.1")
    pub = subprocess.Popen([PY, str(HERE / "bag_synth_pub.py"), "--out", str(tmp_path / "a.npz"),
                            "--samples", "300", "--rate", "100"], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        wait_for(lambda: _count(bag) > 200, timeout=30, what="synced messages")
        out = subprocess.run([PY, "-m", "twip_bringup.cli", "bag", "reindex", str(bag)],
                             capture_output=True, text=True, timeout=30)
        assert out.returncode == 1 and "being recorded" in out.stderr
        info = subprocess.run([PY, "-m", "twip_bringup.cli", "bag", "info", str(bag)],
                              capture_output=True, text=True, timeout=30)
        assert info.returncode == 0 and "reading a snapshot" in info.stderr, info.stderr
        assert not reindex.is_complete(reindex.mcap_path(bag))  # the live file is untouched
        assert pub.wait(timeout=30) == 0
    finally:
        stop(pub)
        out = stop(rec)
    assert rec.returncode == 0, out
    with Reader(bag) as r:  # the recorder finished its own file: nothing was lost
        counts = {c.topic: c.msgcount for c in r.connections}
    n = counts[contract.topic("hands_left").name]  # reliable: all but a discovery-late start
    assert 297 <= n <= 300


def test_a_reader_stopped_by_sigterm_leaves_no_recovered_copy(complete_bag, tmp_path):
    """`twip replay` of a footer-less bag reads a recovered copy in the temp folder; SIGTERM
    (timeout, systemd) must end it with its cleanups, as Ctrl-C does: no copy left behind."""
    import signal
    import time
    work = tmp_path / "cut"
    _truncated_copy(complete_bag, work, 0.6)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen([PY, "-m", "twip_bringup.cli", "replay", str(work), "--rate", "0.05"],
                            env={**os.environ, "TMPDIR": str(tmp)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        while not any(tmp.iterdir()):  # the copy is being read
            assert proc.poll() is None and time.monotonic() - t0 < 30, proc.communicate()
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert list(tmp.iterdir()) == [], list(tmp.iterdir())


def _chunk_offsets(path) -> list:
    """(offset, length) of every chunk record of an MCAP, walking its records."""
    import struct
    data = path.read_bytes()
    pos, out = 8, []
    while pos + 9 <= len(data):
        op, (length,) = data[pos], struct.unpack_from("<Q", data, pos + 1)
        if op == 0x06:  # Chunk
            out.append((pos, 9 + length))
        if op in (0x0F, 0x02):  # DataEnd, Footer
            break
        pos += 9 + length
    return out


def test_a_damaged_chunk_is_skipped_the_chunks_after_it_kept_and_the_original_too(
        complete_bag, tmp_path):
    # the reviewer's case: one flipped bit in a chunk made reindex drop every chunk after it
    # and replace the only copy (exit 0)
    full = _file_order(complete_bag)
    work = tmp_path / "flip"
    shutil.copytree(complete_bag, work)
    path = reindex.mcap_path(work)
    chunks = _chunk_offsets(path)
    assert len(chunks) >= 4, chunks
    off, length = chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    data[off + length - 5] ^= 0x10  # inside the chunk's records: its CRC no longer matches
    path.write_bytes(bytes(data))
    rep = reindex.reindex(work, force=True)
    assert [o for o, _ in rep.skipped] == [off] and rep.skipped[0][1] == length
    kept = work / (path.name + ".orig")
    assert rep.kept == [kept] and kept.read_bytes() == bytes(data)  # nothing is lost
    assert f"skipped 1 damaged records ({length} bytes, the first at byte {off})" in \
        rep.summary() and f"the original is kept as {kept}" in rep.summary()
    got = _file_order(work)
    assert 0 < len(got) < len(full) and got[-1] == full[-1]  # the chunks after it are there
    it = iter(full)
    assert all(m in it for m in got)  # the messages of the other chunks, in order
    with Reader(work) as rr:
        assert sum(1 for _ in rr.messages()) == len(got)


def test_reindex_force_of_a_complete_bag_drops_nothing_and_says_so(complete_bag, tmp_path):
    # the old summary and footer were counted as "dropped trailing bytes" (32480 of them)
    work = tmp_path / "force"
    shutil.copytree(complete_bag, work)
    full = _file_order(complete_bag)
    rep = reindex.reindex(work, force=True)
    assert rep.bytes_dropped == 0 and rep.skipped == [] and rep.kept == []
    assert "no trailing bytes dropped" in rep.summary() and "dropped 0" not in rep.summary()
    assert _file_order(work) == full


def test_an_unreadable_metadata_yaml_is_kept_before_a_new_one_is_written(complete_bag, tmp_path):
    work = tmp_path / "meta"
    _truncated_copy(complete_bag, work, 0.5)  # a torn tail only: no copy of the .mcap
    with open(work / "metadata.yaml", "ab") as f:
        f.write(b"# \xff\n")  # not UTF-8: it held the recorder's run info (custom_data)
    old = (work / "metadata.yaml").read_bytes()
    rep = reindex.reindex(work)
    assert rep.kept == [work / "metadata.yaml.orig"] and rep.skipped == []
    assert (work / "metadata.yaml.orig").read_bytes() == old
    assert yaml.safe_load((work / "metadata.yaml").read_text())
    assert not list(work.glob("*.mcap.orig"))  # a torn tail is all it left out


def test_reindex_of_the_mcap_file_refreshes_its_folder_s_metadata(complete_bag, tmp_path):
    work = tmp_path / "file"
    path = _truncated_copy(complete_bag, work, 0.4)
    rep = reindex.reindex(path)  # the file, not the folder
    assert _count(work) == rep.messages == len(_file_order(work)) > 0


@pytest.mark.parametrize("info, words", [
    ("hello", "rosbag2_bagfile_information: expected a mapping, got 'hello'"),
    ("{relative_file_paths: null}", "relative_file_paths: expected a list of file names"),
    ("{relative_file_paths: [5]}", "relative_file_paths: expected a list of file names, got [5]"),
    ("{relative_file_paths: [bag_0.mcap], custom_data: [1, 2]}",
     "custom_data: expected a mapping, got [1, 2]"),
    ("{relative_file_paths: [bag_0.mcap], topics_with_message_count: [{message_count: 3}]}",
     "topics_with_message_count[0]: expected topic_metadata with a name and a type"),
])
def test_a_metadata_yaml_of_the_wrong_shape_is_named(tmp_path, info, words):
    from twip_bringup.bag import metadata as md
    (tmp_path / "metadata.yaml").write_text(f"rosbag2_bagfile_information: {info}\n")
    with pytest.raises(ValueError) as e:
        md.read(tmp_path)
    assert str(e.value).startswith(f"{tmp_path / 'metadata.yaml'}: {words}"), e.value


def test_the_tools_take_a_bag_whose_metadata_yaml_has_the_wrong_shape(complete_bag, tmp_path):
    # were tracebacks (TypeError, AttributeError) in bag info, reindex and analyze
    work = tmp_path / "shape"
    path = _truncated_copy(complete_bag, work, 0.5)
    bad = "rosbag2_bagfile_information: {relative_file_paths: [bag_0.mcap], custom_data: [1]}\n"
    (work / "metadata.yaml").write_text(bad)
    for argv in (["bag", "info", work], ["analyze", work, "--source", "truth"]):
        out = subprocess.run([PY, "-m", "twip_bringup.cli", *map(str, argv)],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0 and "Traceback" not in out.stderr, (argv, out.stderr)
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "bag", "reindex", str(work)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    assert f"the original is kept as {work / 'metadata.yaml.orig'}" in out.stdout
    assert (work / "metadata.yaml.orig").read_text() == bad
    assert reindex.is_complete(path) and not list(work.glob("*.reindex"))
    assert _count(work) == len(_file_order(work)) > 0


def test_a_complete_mcap_without_a_summary_is_read_and_reindexed(complete_bag, tmp_path):
    # the format allows a footer with summary_start 0; get_summary() is then None (a traceback
    # in bag info, analyze and reindex before)
    work = tmp_path / "nosummary"
    shutil.copytree(complete_bag, work)
    path = reindex.mcap_path(work)
    data = bytearray(path.read_bytes())
    footer = len(data) - 8 - 29  # magic, footer record (opcode, length, 8 + 8 + 4)
    assert data[footer] == 0x02
    data[footer + 9:footer + 17] = bytes(8)  # summary_start = 0: "no summary section"
    path.write_bytes(bytes(data))
    assert reindex.has_footer(path) and not reindex.is_complete(path)
    out = subprocess.run([PY, "-m", "twip_bringup.cli", "bag", "info", str(work)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and f"twip: {work}: no summary section: reading a recovered " \
        "copy" in out.stderr, out.stderr
    rep = reindex.reindex(work)
    assert rep.messages == len(_file_order(complete_bag)) and rep.kept == []
    assert reindex.is_complete(path) and _file_order(work) == _file_order(complete_bag)
