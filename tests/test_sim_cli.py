"""`twip sim` and `twip sweep`: the documented JSON schema, plots, and refused bad input."""
import json

import pytest

from twip_bringup.cli import main


def test_twip_sim_json_schema_and_plot(tmp_path, capsys):
    png = tmp_path / "walk.png"
    assert main(["sim", "--scenario", "walk_assist", "--seed", "3", "--json", "--plot",
                 str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["scenario"], out["params"], out["seed"]) == ("walk_assist", "paper", 3)
    assert out["outer_loops"] == "delivered" and out["overrides"] == []
    m = out["metrics"]
    assert set(m["psi"]) == {"rise_time_s", "settling_time_s", "overshoot_deg", "mae_deg",
                             "rmse_deg"}
    assert set(m["position"]) == {"overshoot_mm", "mae_mm", "rmse_mm"}
    for k in ("steady_speed_mps", "turn_rate_dps", "stop_distance_m"):
        assert isinstance(m[k], float)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_twip_sim_goto_figures(capsys):
    assert main(["sim", "--scenario", "goto", "--json", "--no-noise", "--paper-outer-loops"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["outer_loops"] == "paper"
    assert "design.velocity.kp=0.0335" in out["overrides"]  # Eq. (15), from config/design.yaml
    m = out["metrics"]
    assert "final_error_m" in m and "final_heading_error_deg" in m


def test_twip_sim_refuses_bad_input(capsys):
    with pytest.raises(SystemExit) as e:  # refused at parse time, naming --params
        main(["sim", "--scenario", "velocity", "--params", "nosuch"])
    assert e.value.code == 2 and "--params: 'nosuch'" in capsys.readouterr().err
    assert main(["sim", "--scenario", "velocity", "--set", "design.velocity.kp"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["sim", "--scenario", "velocity", "--set", "cascade.velocity.bogus=1"]) == 2
    assert "velocity.bogus" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["sim", "--scenario", "nosuch"])


def test_twip_sweep_json(tmp_path, capsys):
    assert main(["sweep", "--limit", "3", "--balance-points", "1", "--json", "--hist",
                 str(tmp_path / "h.png")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plants"] == 3 and out["balanced"] == 3 and out["settled"] == 3
    assert set(out["worst"]) == {"psi", "position"} and out["wall_s"] > 0
    assert out["kernel_load_s"] >= 0
    assert (tmp_path / "h.png").stat().st_size > 5_000


def test_sim_config_refuses_a_number_written_as_a_string_naming_the_key():
    from twip_sim._cfg import SimConfigError, load_sim_config
    with pytest.raises(SimConfigError, match=r"plant_sim.actuation_delay_s='5e-3'.*5.0e-3"):
        load_sim_config(overrides={"actuation_delay_s": "5e-3"})
