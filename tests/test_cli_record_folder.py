"""`twip launch --record DIR` replaces only a previous twip run: a folder with anything a run
does not write (or without a run marker) is refused at parse time, exit 2, naming the folder and
the unexpected entries, and nothing in it is deleted. No ROS graph is started here: the refusals
happen before any work, and the replacement is `cmd_launch._prepare`, which the run calls."""
import pathlib

import pytest

from twip_bringup import cli_types as T
from twip_bringup import cmd_launch
from cli_run import run_cli


_run = run_cli


def _fake_run(d: pathlib.Path) -> list:
    """The files `twip launch --record d` writes (real files, placeholder contents)."""
    files = ["params_run.yaml", "run.json", "run.npz", "bag/bag_0.mcap", "bag/metadata.yaml",
             "logs/plant_sim.log", "logs/recorder.log", "plots/walk_assist.png"]
    for f in files:
        (d / f).parent.mkdir(parents=True, exist_ok=True)
        (d / f).write_text("x")
    return files


def _tree(d: pathlib.Path) -> dict:
    return {str(p.relative_to(d)): p.read_text() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("layout,named", [
    # the reviewer's case: an empty bag/ and a thesis; no run marker
    ({"bag/": None, "thesis.txt": "thesis"}, "thesis.txt"),
    # a run's marker, but a file no run writes beside it
    ({"params_run.yaml": "x", "run.json": "{}", "thesis.txt": "thesis"}, "thesis.txt"),
    # a run's marker, and a foreign file inside a run's subfolder
    ({"run.json": "{}", "logs/plant_sim.log": "x", "logs/notes.txt": "mine"}, "logs/notes.txt"),
    ({"params_run.yaml": "x", "bag/bag_0.mcap": "x", "bag/analysis.ipynb": "mine"},
     "bag/analysis.ipynb"),
    # only what a run writes, but no marker
    ({"bag/bag_0.mcap": "x", "logs/a.log": "x"}, "no params_run.yaml or run.json"),
    ({"data/": None}, "data/"),
])
def test_record_refuses_a_folder_that_is_not_exactly_a_twip_run_and_deletes_nothing(
        layout, named, tmp_path, capsys):
    d = tmp_path / "precious"
    d.mkdir()
    for name, text in layout.items():
        p = d / name
        if text is None:
            p.mkdir(parents=True, exist_ok=True)
        else:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text)
    before = _tree(d), sorted(str(p) for p in d.rglob("*"))
    rc, err = _run(["launch", "--scenario", "balance", "--duration", "0.5", "--record", d,
                    "--quiet"], capsys)
    assert rc == 2, err
    assert f"--record: {d}: exists and is not a twip run folder" in err, err
    assert named in err, err
    assert "Traceback" not in err
    assert (_tree(d), sorted(str(p) for p in d.rglob("*"))) == before
    # the check at run time (the folder may have changed since parsing) refuses the same way
    with pytest.raises(T.UsageError, match="not a twip run folder"):
        cmd_launch._prepare(d)
    assert (_tree(d), sorted(str(p) for p in d.rglob("*"))) == before


def test_a_previous_twip_run_is_replaced_and_said(tmp_path, capsys):
    d = tmp_path / "run"
    d.mkdir()
    files = _fake_run(d)
    assert cmd_launch.run_folder(str(d)) == str(d)  # accepted at parse time
    cmd_launch._prepare(d)
    err = capsys.readouterr().err
    assert f"--record {d}: replacing the previous twip run there ({len(files)} files)" in err
    assert d.is_dir() and list(d.iterdir()) == []


def test_a_missing_or_empty_folder_is_accepted(tmp_path):
    assert cmd_launch.run_folder(str(tmp_path / "new")) == str(tmp_path / "new")
    (tmp_path / "empty").mkdir()
    assert cmd_launch.run_folder(str(tmp_path / "empty")) == str(tmp_path / "empty")
