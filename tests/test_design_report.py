"""`twip design` glue: the report on a reduced grid (the 1331-plant run is `twip design`/bench)."""
import json

import pytest

from twip_bringup.cmd_design import _jsonable, design_report


@pytest.fixture(scope="module")
def rep():
    return design_report("paper", cfg={"sweep": {"sections": 1}})


def test_report_keys_and_values(rep):
    assert rep["b_max"]["psi_paper_weight"] == pytest.approx(0.312, abs=1e-3)
    assert rep["b_max"]["phi"] == pytest.approx(0.4018, abs=5e-4)
    assert rep["printed"]["psi"]["closed_loop_stable"] is False
    assert rep["printed"]["phi"]["closed_loop_stable"] is True
    assert rep["printed"]["phi"]["b"] == pytest.approx(0.4018, abs=5e-4)
    g = rep["gap_sweep"]
    assert g["plants"] == 8 and 0 < g["max_nugap"] <= g["max_gap"] <= 1
    for k in ("psi", "phi"):
        d = rep["delivered"][k]
        assert d["rate_hz"] == 40.0 and d["delay_s"] == 0.005
        assert d["all_stable"] is True and d["worst_margin"] > 0.1
    # both outer-loop sets checked in the cascade: delivered (with its speed low-pass) and Eq. 15/19
    o = rep["outer"]
    assert (o["C_v"]["paper_kp"], o["C_v"]["paper_ki"], o["C_p"]["paper_kp"]) == (0.0335, 0.0335, 0.09)
    assert o["speed_filter_tc_s"] > 0 and o["C_p"]["kp"] != o["C_p"]["paper_kp"]
    # the delivered set is checked on the speed its velocity loop regulates (config/control.yaml)
    from twip_control.cores.config import load_control_config
    assert o["momentum_lever_m"] == load_control_config()["cascade"]["momentum_lever_m"] > 0
    assert rep["cascade"]["nominal"]["velocity"]["worst_gain_margin_db"] > \
        rep["cascade_paper"]["nominal"]["velocity"]["worst_gain_margin_db"] + 10
    for key in ("cascade", "cascade_paper"):
        for lvl in ("balance", "velocity", "position"):
            assert rep[key]["grid"][lvl]["all_stable"] is True, (key, lvl)
    assert rep["cascade"]["nominal"]["velocity"]["worst_phase_margin_deg"] > \
        rep["cascade_paper"]["nominal"]["velocity"]["worst_phase_margin_deg"]
    assert rep["wall_s"] > 0
    # every loop proven stable for any delay sequence in [0, varying_delay_max_s]
    from twip_control.design.config import load_design_config
    vmax = load_design_config()["varying_delay_max_s"]
    for key in ("psi", "phi", "cascade"):
        v = rep["varying_delay"][key]
        assert v["delay_range_s"] == [0.0, vmax] and v["plants"] == g["plants"], key
        assert v["all_certified"] is True and v["worst_bound"] < 1.0, (key, v)
    json.dumps(_jsonable(rep))  # serializable


def test_delivered_loops_are_verified_at_every_delay_up_to_one_period(rep):
    """plant_sim's realtime mode applies each command when it arrives, anywhere in the period:
    the delivered loops and the cascade are checked at delays 0..T, not only the 5 ms budget."""
    T = 1.0 / rep["config"]["rate_hz"]
    for k in ("psi", "phi"):
        by = rep["delivered"][k]["by_delay"]
        assert [x["delay_s"] for x in by] == pytest.approx([i * T / 10 for i in range(11)])
        assert all(x["all_stable"] and x["max_spectral_radius"] < 1.0 for x in by), k
        pm = [x["worst_phase_margin_deg"] for x in by]
        assert pm == sorted(pm, reverse=True) and pm[-1] > 0, k  # delay only eats phase
    for lvl in ("balance", "velocity", "position"):
        assert rep["cascade"]["grid_to_period"][lvl]["all_stable"] is True, lvl


def test_table_has_the_issue_columns(rep):
    from twip_control.design.report import format_table

    t = format_table(rep)
    assert [c.strip() for c in t.splitlines()[0].split("|")] == ["quantity", "paper", "ours", "note"]
    for needle in ("poles of Eq. (3)", "b_max, W_psi G_S", "printed K_inf^psi (9)",
                   "max gap over 8 plants", "our balance loop on all 8 plants",
                   "velocity loop over our balance loop (delivered)",
                   "velocity loop over our balance loop (paper gains)"):
        assert needle in t


def test_cli_rejects_unknown_param_set(capsys):
    import argparse

    from twip_bringup import cmd_design

    parser = argparse.ArgumentParser(prog="twip")
    cmd_design.add_parser(parser.add_subparsers(dest="command"))
    with pytest.raises(SystemExit) as e:  # refused at parse time, naming the option
        parser.parse_args(["design", "--params", "nope", "--quiet"])
    assert e.value.code == 2 and "--params: 'nope'" in capsys.readouterr().err
