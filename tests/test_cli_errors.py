"""Every `twip` subcommand refuses bad input before any work, naming the option and the value
(exit 2); runtime failures exit 1; output folders are created (and said) or refused up front."""
import pathlib

import pytest

from twip_bringup.cli import main
from cli_run import run_cli


_run = run_cli


BAD_VALUES = [
    # (argv, option, value as the error shows it)
    (["sim", "--scenario", "balance", "--seed", "-1"], "--seed", "-1"),
    (["sim", "--scenario", "balance", "--seed", "1.5"], "--seed", "1.5"),
    (["sim", "--scenario", "balance", "--seed", str(2**31)], "--seed", str(2**31)),
    (["sim", "--scenario", "balance", "--balance-point", "nan"], "--balance-point", "nan"),
    (["sim", "--scenario", "balance", "--balance-point", "45"], "--balance-point", "45"),
    # a value with an exponent, -inf, -nan reach the option's own check ("expected one
    # argument" before: argparse took them for options)
    (["sim", "--scenario", "balance", "--balance-point", "-inf"], "--balance-point", "-inf"),
    (["sim", "--scenario", "balance", "--balance-point", "-4.5e1"], "--balance-point",
     "-4.5e1"),
    (["sim", "--scenario", "balance", "--seed", "-1e1"], "--seed", "-1e1"),
    (["analyze", "{tmp}", "--psi-target", "-nan"], "--psi-target", "-nan"),
    (["sweep", "--limit", "-1"], "--limit", "-1"),
    (["sweep", "--limit", "0"], "--limit", "0"),
    (["sweep", "--seeds", "0", "-5"], "--seeds", "-5"),
    (["sweep", "--balance-points", "0", "inf"], "--balance-points", "inf"),
    (["launch", "--seed", "-1"], "--seed", "-1"),
    (["launch", "--duration", "-5"], "--duration", "-5"),
    (["launch", "--duration", "nan"], "--duration", "nan"),
    (["launch", "--duration", "0.01"], "--duration", "0.01"),
    (["bench", "--realtime-s", "nan"], "--realtime-s", "nan"),
    (["bench", "--realtime-s", "0"], "--realtime-s", "0"),
    (["bench", "--soak", "--soak-minutes", "-1"], "--soak-minutes", "-1"),
    (["analyze", "--live", "--samples", "1"], "--samples", "1"),
    (["analyze", "{tmp}", "--psi-target", "nan"], "--psi-target", "nan"),
    (["analyze", "{tmp}", "--window", "0", "nan"], "--window", "nan"),
    (["replay", "{tmp}", "--rate", "0"], "--rate", "0"),
    (["replay", "{tmp}", "--rate", "-2"], "--rate", "-2"),
    (["replay", "{tmp}", "--rate", "1e-308"], "--rate", "1e-308"),  # an OverflowError later
    (["sim", "--scenario", "balance", "--plot", "~nosuchuser/x.png"], "--plot", "~nosuchuser"),
    (["sim", "--scenario", "balance", "--plot", "/tmp/" + "a" * 300 + ".png"], "--plot",
     "File name too long"),
    (["replay", "{tmp}", "--wait-for-subscribers", "-1"], "--wait-for-subscribers", "-1"),
    (["teleop", "--rate", "0.1"], "--rate", "0.1"),
    (["teleop", "--step", "0"], "--step", "0"),
    (["teleop", "--max-force", "1000"], "--max-force", "1000"),
    (["teleop", "--step", "50", "--max-force", "40"], "--step", "50"),
    (["devices", "emulate", "--period", "0"], "--period", "0"),
    (["devices", "emulate", "--hz", "-1"], "--hz", "-1"),
    (["devices", "emulate", "--pitch-deg", "nan"], "--pitch-deg", "nan"),
    (["devices", "emulate", "--duration", "-1"], "--duration", "-1"),
    (["devices", "probe", "--imu", "{tmp}/x", "--samples", "0"], "--samples", "0"),
    (["devices", "probe", "--mcu", "{tmp}/x", "--rate", "inf"], "--rate", "inf"),
    (["devices", "probe", "--imu", "{tmp}/x", "--rate", "1e-300"], "--rate", "1e-300"),
    (["devices", "emulate", "--period", "1e-300"], "--period", "1e-300"),
]


@pytest.mark.parametrize("argv,option,value", BAD_VALUES,
                         ids=[" ".join(a[:1] + [o, v]) for a, o, v in BAD_VALUES])
def test_out_of_range_values_are_refused_naming_option_and_value(argv, option, value, tmp_path,
                                                                 capsys):
    (tmp_path / "x").touch()
    rc, err = _run([a.replace("{tmp}", str(tmp_path)) for a in argv], capsys)
    assert rc == 2, err
    assert option in err and value in err, err
    assert "Traceback" not in err


def test_negative_numbers_with_an_exponent_are_values_not_options():
    from twip_bringup.cli import build_parser
    p = build_parser()
    args = p.parse_args(["sim", "--scenario", "balance", "--balance-point", "-2.5e-1"])
    assert args.balance_point == -0.25
    # an option taking several values, and a nested subcommand's parser
    args = p.parse_args(["sweep", "--balance-points", "-1e-1", "-.5", "0.5", "--limit", "2"])
    assert args.balance_points == [-0.1, -0.5, 0.5] and args.limit == 2
    args = p.parse_args(["devices", "emulate", "--pitch-deg", "-1E1"])
    assert args.pitch_deg == -10.0


def test_launch_refuses_a_bad_fault_program_naming_the_field(tmp_path, capsys):
    (tmp_path / "bad.yaml").write_text("- {kind: estop, target: [\n")
    (tmp_path / "bad.json").write_text("[{")
    for spec, words in (('[{"kind": "melt", "target": "imu", "t0": 0, "t1": 1}]', "kind='melt'"),
                        ('[{"kind": "estop", "target": "imu", "t0": 0, "t1": 1}]',
                         "target='imu'"),
                        (str(tmp_path / "none.yaml"), "neither a JSON list nor a file"),
                        (str(tmp_path / "bad.yaml"), "not valid YAML"),
                        (str(tmp_path / "bad.json"), "not valid JSON")):
        rc, err = _run(["launch", "--faults", spec], capsys)
        assert rc == 2 and "--faults" in err and words in err, err
    f = tmp_path / "f.yaml"
    f.write_text("- {kind: estop, target: mcu, t0: 1, t1: 2}\n")
    from twip_bringup.cmd_launch import fault_spec
    assert fault_spec(str(f)).text == str(f.resolve()) and fault_spec(" [] ").text == "[]"
    assert fault_spec(str(f)).program.has("estop") is True
    rc, err = _run(["launch", "--backend", "emulated", "--faults", str(f)], capsys)
    assert rc == 2 and "an estop fault with --backend emulated" in err, err


def test_launch_refuses_a_duration_too_short_for_metrics_naming_the_minimum(capsys):
    """Below one control period plant_sim runs 1 sample and the summary has no metrics: refused
    at parse time, before any node starts, naming the minimum (0 still means the scenario's)."""
    from twip_bringup import cli_types as T
    from twip_msgs_py.node_tools import design_rate_hz
    lo = 1.0 / design_rate_hz()
    for text in ("0.01", f"{lo * 0.9:g}"):
        rc, err = _run(["launch", "--scenario", "balance", "--duration", text], capsys)
        assert rc == 2, err
        assert f"--duration: {text} is too short" in err and f">= {lo:g} s" in err, err
        assert "2 samples" in err, err
    assert T.run_duration(f"{lo:g}") == lo and T.run_duration("0") == 0.0
    import dataclasses  # the minimum gives plant_sim the 2 samples
    from twip_sim import scenarios
    sc = dataclasses.replace(scenarios.get("balance"), duration_s=lo)
    assert sc.n_samples(lo) == T.MIN_RUN_SAMPLES


@pytest.mark.parametrize("argv,needs", [
    (["--soak-minutes", "1"], "--soak-minutes 1 needs --soak"),
    (["--soak", "--soak-minutes", "1", "--realtime-s", "5"],
     "--realtime-s 5 needs the graph part (--soak alone runs only the soak: add --only graph)"),
    (["--only", "floor", "--realtime-s", "5"],
     "--realtime-s 5 needs the graph part (--only floor leaves it out: add --only graph)"),
])
def test_bench_refuses_an_option_that_would_be_ignored_naming_what_it_needs(argv, needs,
                                                                          capsys):
    """Refused before any part runs (the reviewer's `--soak-minutes 1` ran the whole bench and
    no soak): exit 2, nothing measured, nothing on stdout."""
    try:
        rc = main(["bench"] + argv)
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    assert rc == 2 and needs in err, err
    assert out == "" and "[bench]" not in err, (out, err)


def test_sweep_refuses_repeated_seeds_and_balance_points(capsys):
    rc, err = _run(["sweep", "--seeds", "1", "1", "--limit", "1", "--hist", ""], capsys)
    assert rc == 2 and "--seeds 1 1" in err and "repeated" in err
    rc, err = _run(["sweep", "--balance-points", "0.5", "0.5", "--limit", "1", "--hist", ""],
                   capsys)
    assert rc == 2 and "--balance-points" in err and "0.5" in err


@pytest.mark.parametrize("argv,option", [
    (["sim", "--scenario", "balance", "--plot", "{f}/x.png"], "--plot"),
    (["sweep", "--hist", "{f}/h.png"], "--hist"),
    (["analyze", "{tmp}", "--csv", "{f}/runs.csv"], "--csv"),
    (["analyze", "{tmp}", "--plot", "{f}/plots"], "--plot"),
    (["launch", "--record", "{f}/run"], "--record"),
    (["devices", "emulate", "--dir", "{f}/links"], "--dir"),
])
def test_an_output_path_that_cannot_be_written_is_refused_before_any_work(argv, option,
                                                                         tmp_path, capsys):
    """Under a regular file no folder can be made: refused at parse time (the sweep would
    otherwise compute 1331 plants first), naming the option and the path."""
    f = tmp_path / "a_file"
    f.write_text("")
    rc, err = _run([a.replace("{f}", str(f)).replace("{tmp}", str(tmp_path)) for a in argv],
                   capsys)
    assert rc == 2, err
    assert option in err and str(f) in err and "is not a folder" in err, err


def test_an_output_path_the_kernel_refuses_is_found_by_a_write_probe(capsys):
    """os.access says yes to root everywhere; the up-front write probe does not."""
    if not pathlib.Path("/proc/self").exists():
        pytest.skip("needs Linux /proc")
    rc, err = _run(["sweep", "--hist", "/proc/twip_h.png"], capsys)
    assert rc == 2 and "--hist /proc/twip_h.png" in err and "cannot write" in err, err


def test_a_file_path_that_is_a_folder_is_refused(tmp_path, capsys):
    rc, err = _run(["sweep", "--hist", tmp_path], capsys)
    assert rc == 2 and "--hist" in err and "is a folder" in err


def test_a_missing_output_folder_is_created_and_said(tmp_path, capsys):
    png = tmp_path / "new" / "deeper" / "b.png"
    rc, err = _run(["sim", "--scenario", "balance", "--no-noise", "--balance-point", "0",
                    "--plot", png], capsys)
    assert rc == 0, err
    assert f"created folder {png.parent} for --plot {png}" in err
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_launch_refuses_a_record_folder_that_is_not_a_twip_run_and_deletes_nothing(tmp_path,
                                                                                  capsys):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("precious")
    rc, err = _run(["launch", "--record", d], capsys)
    assert rc == 2 and "--record" in err and str(d) in err and "not a twip run folder" in err
    assert (d / "thesis.tex").read_text() == "precious"


def test_missing_inputs_are_usage_errors_unreadable_ones_runtime_failures(tmp_path, capsys):
    for argv in (["bag", "info", tmp_path / "nope"], ["bag", "reindex", tmp_path / "nope"],
                 ["replay", tmp_path / "nope"], ["analyze", tmp_path / "nope"],
                 ["devices", "probe", "--imu", tmp_path / "nope"]):
        rc, err = _run(argv, capsys)
        assert rc == 2 and str(tmp_path / "nope") in err and "no such file" in err, (argv, err)
    (tmp_path / "empty").mkdir()
    for argv in (["bag", "info", tmp_path / "empty"], ["replay", tmp_path / "empty"],
                 ["analyze", tmp_path / "empty"]):
        rc, err = _run(argv, capsys)
        assert rc == 1 and "empty" in err and "Traceback" not in err, (argv, err)


def test_analyze_refuses_live_with_bags_and_samples_without_live(tmp_path, capsys):
    rc, err = _run(["analyze", "--live", tmp_path], capsys)
    assert rc == 2 and "--live" in err and str(tmp_path) in err
    rc, err = _run(["analyze", tmp_path, "--samples", "5"], capsys)
    assert rc == 2 and "--samples 5" in err and "--live" in err


def test_help_of_every_subcommand_works(capsys):
    from twip_bringup.cli import SUBCOMMANDS
    for mod in SUBCOMMANDS:
        name = mod.rsplit("cmd_", 1)[1]
        rc, _ = _run([name, "--help"], capsys)
        assert rc == 0, name


def test_set_values_that_are_not_finite_or_not_yaml_are_refused(capsys):
    for bad, needle in (("design.velocity.kp=nan", "nan is not a finite number"),
                        ("design.velocity.kp=[1", "is not YAML")):
        rc, err = _run(["sim", "--scenario", "balance", "--set", bad], capsys)
        assert rc == 2 and "--set" in err and bad in err and needle in err, err


def test_set_values_the_design_and_plant_loaders_refuse_are_named_as_the_set_item(capsys):
    # design and plant_sim keys are checked by their loaders after --set is parsed; the
    # refusal names the --set item (it named only "config key design.rate_hz=0")
    for cmd in (["sim", "--scenario", "balance"], ["sweep", "--limit", "1", "--hist", ""]):
        for bad, needle in (("design.rate_hz=0", "must be > 0"),
                            ("plant_sim.noise=maybe", "expected true or false")):
            rc, err = _run(cmd + ["--set", bad], capsys)
            assert rc == 2 and f"--set {bad!r}: " in err and needle in err, err


def test_set_value_in_e_notation_reaches_the_run_as_a_number(capsys):
    """YAML 1.1 reads 5e-3 as a string: it reached the plant as '5e-3' (TypeError traceback)."""
    import json
    rc = main(["sim", "--scenario", "balance", "--no-noise", "--json", "--set",
               "plant_sim.actuation_delay_s=5e-3"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["overrides"] == ["plant_sim.actuation_delay_s=0.005"]


@pytest.mark.parametrize("argv", [["sim", "--scenario", "balance", "--plot", "{tmp}/fig.txt"],
                                  ["sim", "--scenario", "balance", "--plot", "{tmp}/fig"],
                                  ["sweep", "--hist", "{tmp}/h.csv"]])
def test_a_plot_path_matplotlib_cannot_write_is_refused_up_front(argv, tmp_path, capsys):
    rc, err = _run([a.replace("{tmp}", str(tmp_path)) for a in argv], capsys)
    assert rc == 2 and str(tmp_path) in err and "expected an image file name" in err, err


def test_replay_by_stamp_refuses_a_bag_with_undecodable_messages_naming_them(tmp_path, capsys):
    from test_bag_analyze import _bag_with_bad_messages
    bag = _bag_with_bad_messages(tmp_path / "bad")
    rc, err = _run(["replay", bag, "--timing", "stamp"], capsys)
    assert rc == 1 and "/imu/data: 1 message(s) cannot be decoded" in err, err


def test_analyze_says_when_the_window_holds_nothing(tmp_path, capsys):
    from test_bag_analyze import _bag_with_bad_messages
    bag = _bag_with_bad_messages(tmp_path / "bad")
    rc, err = _run(["analyze", bag, "--window", "100", "200"], capsys)
    assert rc == 1 and "--window 100 200: no message stamped inside" in err, err
    assert "span 0 .. 2.475 s" in err


def test_analyze_plots_of_bags_with_the_same_name_do_not_overwrite_each_other(tmp_path,
                                                                                capsys):
    import json
    from test_bag_analyze import _bag_with_bad_messages
    bags = [_bag_with_bad_messages(tmp_path / run / "bag") for run in ("a", "b")]
    rc = main(["analyze", *map(str, bags), "--json", "--plot", str(tmp_path / "plots")])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert [pathlib.Path(r["plot"]).name for r in out] == ["a_bag.png", "b_bag.png"]
    assert all(pathlib.Path(r["plot"]).stat().st_size > 10_000 for r in out)


def test_launch_a_node_refusing_its_config_is_exit_2_with_the_reason_even_quiet(tmp_path):
    """The node's own error line (it names the key) is shown, not only its exit status."""
    import os
    import shutil
    import subprocess
    import sys
    root = pathlib.Path(__file__).resolve().parents[1]
    cfg = tmp_path / "config"
    shutil.copytree(root / "config", cfg)
    text = (cfg / "control.yaml").read_text()
    steering = text.index("\nsteering:")  # its section (cascade has a voltage_limit_v too)
    head, tail = text[:steering], text[steering:]
    assert "voltage_limit_v: 5.0" in tail
    (cfg / "control.yaml").write_text(head + tail.replace("voltage_limit_v: 5.0",
                                                          "voltage_limit_v: -3.0", 1))
    p = subprocess.run([sys.executable, "-m", "twip_bringup.cli", "launch", "--quiet",
                        "--duration", "1"], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "TWIP_CONFIG_DIR": str(cfg)})
    assert p.returncode == 2, p.stdout[-2000:] + p.stderr[-2000:]
    assert "refused its configuration" in p.stderr and "voltage_limit_v=-3.0" in p.stderr, \
        p.stderr


def test_replay_says_when_a_topic_has_no_subscriber_after_the_wait(tmp_path):
    """Published into the void, the messages are gone: the replay says so (and still plays)."""
    import subprocess
    import sys
    from test_bag_analyze import _bag_with_bad_messages
    bag = _bag_with_bad_messages(tmp_path / "bag")
    p = subprocess.run([sys.executable, "-m", "twip_bringup.cli", "replay", str(bag),
                        "--topics", "device_motor_cmd", "--rate", "50",
                        "--wait-for-subscribers", "0.2"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "no subscriber on /device/motor_cmd after --wait-for-subscribers 0.2 s" in p.stderr


@pytest.mark.parametrize("bad,needle", [
    ("plant_sim.params=table1", "set by --params"),
    ("plant_sim.balance_point_deg=3", "set by --balance-point"),
    ("mixer.motor_voltage_limit_v=1e9", "outside the range (0.0, 24.0] of this key"),
    ("cascade.balance.voltage_limit_v=-1.0", "outside the range (0.0, 24.0] of this key"),
    ("plant_sim.noise=maybe", "plant_sim.noise='maybe': expected true or false"),
    # a key config/control.yaml does not have changed nothing, while the JSON listed it
    ("imu_driver.pitch_offset_deg=1", "unknown key 'pitch_offset_deg' in imu_driver"),
    ("handrail_intent.bogus=1", "unknown key 'bogus' in handrail_intent"),
    ("cascade.nosuch.kp=1", "cascade has no section 'nosuch'"),
    ("cascade.velocity=3", "cascade.velocity is a section"),
    ("cascade.devices.encoder.counts_per_rev=true",
     "expected a number, like the default cascade.devices.encoder.counts_per_rev=4096"),
    ("cascade.velocity.restore_balance_point_after_walk=1", "expected true or false"),
])
def test_set_keys_the_run_would_ignore_or_a_node_would_refuse_are_refused(bad, needle, capsys):
    rc, err = _run(["sim", "--scenario", "balance", "--set", bad], capsys)
    assert rc == 2 and needle in err, err


def test_launch_refuses_conflicting_options_before_creating_the_run_folder(tmp_path, capsys):
    run = tmp_path / "new" / "run"
    rc, err = _run(["launch", "--backend", "emulated", "--record", str(run), "--faults",
                    '[{"kind": "estop", "target": "mcu", "t0": 5, "t1": 5.5}]'], capsys)
    assert rc == 2 and "an estop fault with --backend emulated" in err, err
    assert "created folder" not in err and not (tmp_path / "new").exists()


def test_replay_refuses_an_option_that_would_do_nothing(tmp_path, capsys):
    (tmp_path / "x").touch()
    rc, err = _run(["replay", str(tmp_path), "--skip-other-time-bases"], capsys)
    assert rc == 2 and "--skip-other-time-bases needs --timing stamp" in err, err


def test_no_noise_and_a_noise_override_contradict(capsys):
    rc, err = _run(["sim", "--scenario", "balance", "--no-noise", "--set",
                    "plant_sim.noise=true"], capsys)
    assert rc == 2 and "contradicts --no-noise" in err, err  # --no-noise won silently


def test_sweep_refuses_a_bad_set_before_announcing_the_work(capsys):
    rc, err = _run(["sweep", "--limit", "1", "--hist", "", "--set", "imu_driver.bogus=1"],
                   capsys)
    assert rc == 2 and err.strip().splitlines() == [
        "twip sweep: --set 'imu_driver.bogus=1': unknown key 'bogus' in imu_driver; it has "
        "['devices']"], err


def test_a_config_file_that_is_not_yaml_names_file_and_line(tmp_path, monkeypatch, capsys):
    import shutil
    cfg = tmp_path / "config"
    shutil.copytree(pathlib.Path(__file__).resolve().parents[1] / "config", cfg)
    text = (cfg / "control.yaml").read_text().splitlines()
    i = next(n for n, line in enumerate(text) if line.strip().startswith("mode: walk"))
    text[i] = text[i].replace("mode: walk", "mode: [walk,")
    (cfg / "control.yaml").write_text("\n".join(text) + "\n")
    monkeypatch.setenv("TWIP_CONFIG_DIR", str(cfg))
    rc, err = _run(["sim", "--scenario", "balance"], capsys)
    assert rc == 2 and f"{cfg / 'control.yaml'}: line " in err and "not valid YAML" in err, err
    assert "Traceback" not in err


def test_bag_commands_take_a_run_folder_and_name_a_file_that_is_no_bag(tmp_path, capsys):
    from rclpy.serialization import serialize_message
    from twip_bringup import cli_types as T
    from twip_bringup.bag.writer import BagWriter
    from twip_msgs_py import contract
    from twip_msgs_py import convert as cv
    run = tmp_path / "run1"  # the layout of `twip launch --record run1`
    t = contract.topic("imu")
    with BagWriter(run / "bag") as w:
        w.add_topic(t.name, t.msg_type, [])
        for i in range(5):
            w.write(t.name, serialize_message(cv.imu_to_msg(i * 25_000_000, (0.0, 0.0, 0.0, 1.0),
                                                            (0.0, 0.0, 0.0))), i * 25_000_000)
    (run / "run.npz").write_bytes(b"")
    assert T.bag_path(str(run)) == str(run / "bag")
    assert T.bag_path(str(run / "bag")) == str(run / "bag")
    rc = main(["bag", "info", str(run)])
    out = capsys.readouterr().out
    assert rc == 0 and str(run / "bag") in out and "/imu/data" in out, out
    junk = tmp_path / "notes.txt"
    junk.write_text("# not a bag\n")
    for argv in (["bag", "info", junk], ["replay", junk], ["analyze", junk]):
        rc, err = _run(argv, capsys)
        assert rc == 1 and f"{junk}: not an MCAP file" in err, (argv, rc, err)


def test_output_cut_short_by_the_reader_is_not_an_error():
    """`twip topics | head -1`: the reader may close the pipe before the output is written; no
    'failed: [Errno 32] Broken pipe'. Deterministic: the read end is closed before the start."""
    import os
    import subprocess
    import sys
    r_fd, w_fd = os.pipe()
    os.close(r_fd)
    try:
        r = subprocess.run([sys.executable, "-m", "twip_bringup.cli", "topics"], stdout=w_fd,
                           stderr=subprocess.PIPE, text=True, env=dict(os.environ), timeout=60)
    finally:
        os.close(w_fd)
    assert r.returncode == 0 and r.stderr == "", (r.returncode, r.stderr)


def test_a_faults_file_that_is_not_utf8_is_named_and_teleop_help_lists_its_keys(tmp_path,
                                                                                capsys):
    bad = tmp_path / "f.json"
    bad.write_bytes(b"\xff\xfe")
    rc, err = _run(["launch", "--faults", str(bad)], capsys)
    assert rc == 2 and "--faults" in err and "cannot be read as UTF-8" in err, err
    with pytest.raises(SystemExit) as e:  # --help exits 0 after printing
        main(["teleop", "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0
    assert "space           let go" in out and "e               e-stop" in out, out
