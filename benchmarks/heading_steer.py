"""The heading net flown with the heading steer (``heading.steer_gain_per_s``) per gain.

    python benchmarks/heading_steer.py --heading-dir DIR [--params P] [--gains 0 3 6 10]
        [--stage-results RESULTS_DIR] --out FILE

``DIR`` is the ``heading_dir`` of a ``heading`` stage run (``model_dagger/``, its net,
and ``bench/``, its held-out plans; planned if missing). Each gain flies the held-out
heading tasks with the stage's controller (the hold and the recovery as ``--params``
sets them) and with the net alone (no hold). Gain 0 is the stage's own flight: given
``--stage-results`` (the run's ``results_dir``) its per-task table must match it. Each
gain is compared with gain 0 task by task (``heading_compare.compare``: tasks that
succeed in one only, exact McNemar; the paired change of the wp1 heading error,
Wilcoxon). Writes ``--out`` after each gain (README: Headings).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from heading_compare import compare
from paperlib import config
from paperlib.evaluation.heading import HeldOut, fly_batch, held_out
from paperlib.policy.export import load_policy
from planner import machine


def flown(P: config.Params, policy, ho: HeldOut, gain: float, hold: bool) -> pd.DataFrame:
    """Per-task table of one flight of the held-out tasks (heading_tasks.csv's columns)."""
    net, e1, e2, ok, wall, _ = fly_batch(P, policy, ho, hold=hold, steer_gain_per_s=gain)
    df = pd.DataFrame(
        {
            "psi_wp1_deg": np.degrees(ho.headings[:, 0]),
            "psi_wp2_deg": np.degrees(ho.headings[:, 1]),
            "cpc_tf_s": ho.cpc_tf,
            "net_tf_s": net.tf_s,
            "net_wp1_err_m": net.wp1_err_m,
            "net_wp1_heading_err_deg": e1,
            "net_wp2_heading_err_deg": e2,
            "success": ok,
        },
        index=pd.Index(ho.ids, name="task"),
    )
    df.attrs["rollout_wall_s"] = wall
    return df


def summary(df: pd.DataFrame) -> dict[str, Any]:
    """The stage's metrics of one flight (its t_f ratio over the arrived ones)."""
    arrived = np.isfinite(df["net_tf_s"])
    e1 = df["net_wp1_heading_err_deg"]
    return {
        "success_rate": float(df["success"].mean()),
        "arrival_rate": float(arrived.mean()),
        "wp1_heading_err_deg_mean": float(e1.mean()),
        "wp1_heading_err_deg_median": float(e1.median()),
        "wp1_heading_over_20_deg": int((e1 > 20).sum()),
        "wp2_heading_err_deg_mean": float(df["net_wp2_heading_err_deg"].mean()),
        "net_wp1_err_mean_m": float(df["net_wp1_err_m"].mean()),
        "tf_ratio": float(df["net_tf_s"][arrived].mean() / df["cpc_tf_s"][arrived].mean()),
        "tf_ratio_median": float(np.nanmedian(df["net_tf_s"] / df["cpc_tf_s"])),
        "rollout_wall_s": df.attrs["rollout_wall_s"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--heading-dir", type=Path, required=True, help="a heading stage's data")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--gains", type=float, nargs="+", default=[0.0, 3.0, 6.0, 10.0])
    ap.add_argument("--stage-results", type=Path, help="the run's results_dir (gain 0 check)")
    ap.add_argument("--what", default="", help="what the net is, and how it was made")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    if any(g < 0 for g in a.gains):
        ap.error("--gains must be >= 0 (0: the net's own yaw rate)")
    gains = sorted(set(a.gains) | {0.0})
    P = config.load(a.params)
    policy = load_policy(a.heading_dir / "model_dagger")[0]
    ho = held_out(P, a.heading_dir / "bench")
    out: dict[str, Any] = {"what": a.what, "heading_dir": str(a.heading_dir)}
    out["n_tasks"] = len(ho.ids)
    base: dict[bool, pd.DataFrame] = {}
    for g in gains:
        row: dict[str, Any] = {}
        for hold, name in ((P.hold.enabled, "controller"), (False, "net_alone")):
            df = flown(P, policy, ho, g, hold)
            base.setdefault(hold, df)
            row[name] = summary(df) | {"vs_gain_0": compare(df, base[hold])}
            if g == 0 and hold == P.hold.enabled and a.stage_results:
                stage = pd.read_csv(a.stage_results / "tables" / "heading_tasks.csv")
                same = stage.set_index("task")["success"].astype(bool).equals(df["success"])
                row["matches_stage_run"] = bool(same)
            print(g, name, json.dumps(row[name]), flush=True)
        out[f"gain_{g:g}"] = row
        out["machine"] = machine()
        a.out.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
