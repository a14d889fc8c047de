"""Table 2 Place 1 (position_hold): the bounds issue 4 asks for, one check for every test."""


def table2_ok(m: dict) -> dict:
    """{bound: met} for the metrics of one run (``Result.metrics``); None counts as a miss."""
    p, q = m["psi"], m["position"]
    return {"rise": p["rise_time_s"] is not None and p["rise_time_s"] <= 0.40,
            "settling": p["settling_time_s"] is not None and p["settling_time_s"] <= 2.84,
            "psi_mae": p["mae_deg"] is not None and p["mae_deg"] <= 0.178,
            "psi_rmse": p["rmse_deg"] is not None and p["rmse_deg"] <= 0.216,
            "p_mae": q["mae_mm"] is not None and q["mae_mm"] <= 8.9,
            "p_rmse": q["rmse_mm"] is not None and q["rmse_mm"] <= 9.3,
            "psi_overshoot": p["overshoot_deg"] <= 0.97, "p_overshoot": q["overshoot_mm"] <= 11}
