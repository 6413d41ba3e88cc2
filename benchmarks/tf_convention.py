"""The ``sim_compare`` t_f ratio in the paper's convention, from the committed results.

    python benchmarks/tf_convention.py [--params params.yaml] [--results results]
    python benchmarks/tf_convention.py --stage heading [--bench data/heading/bench]

The paper compares "the average time of the CPC trajectories" (1.89 s: a plan's
duration, hover to hover, t_N) with "the average time for the quadrotor to complete the
tasks" by the net, read with the 0.2 m tolerance (1.91 s), so its ratio 1.011 divides a
time read at the tolerance by one read at the full stop. ``sim_compare`` reads both at
the tolerance (``tf_ratio``: the first time within ``sim.arrival_radius_m`` of wp2), which
is stricter on the net by the plans' last 0.2 m. This script gives both, over the tasks
the net arrived on. ``sim_compare.json`` holds the plans' mean t_N over all planned
tasks (``cpc_tN_mean_s``), the per-task table the net's t_f (with the hold where the stage
flew it, and the net alone's, ``net_alone``); the tasks the net did not
arrive on are planned again here (the benchmark tasks are deterministic: their t_f at the
tolerance must equal the table's, which is checked) to take their t_N out of the mean.
Writes ``results/metrics/tf_convention.json``. Seconds: one NLP compile at most.

``--stage heading``: the same for the ``heading`` stage's held-out heading tasks, from its
``tables/heading_tasks.csv`` and its held-out plans under ``--bench`` (read, or planned
again there: about 5 min; their t_f at the tolerance must equal the table's). Writes
``results/metrics/tf_convention_heading.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from paperlib import config
from paperlib.dataset.tasks import sample_task
from paperlib.evaluation.heading import held_out
from paperlib.evaluation.metrics import planned_metrics
from paperlib.evaluation.sim_compare import benchmark_params
from paperlib.planning.multiphase import MultiPhasePlanner
from planner import machine

ROOT = Path(__file__).resolve().parents[1]


def heading(params: Path, res: Path, bench: Path) -> dict:
    """Both ratios of the ``heading`` stage's flights, over the tasks the net arrived on."""
    P = config.load(params)
    ho = held_out(P, bench)
    df = pd.read_csv(res / "tables" / "heading_tasks.csv").set_index("task")
    if list(df.index) != ho.ids:
        raise ValueError(f"{bench} holds other held-out tasks than {res}/tables/heading_tasks.csv")
    if abs(ho.cpc_tf - df["cpc_tf_s"].to_numpy()).max() > 1e-6:
        raise RuntimeError(f"the plans under {bench} arrive at other times than the table's")
    t_n = pd.Series([ho.trajs[i].t_final for i in ho.ids], index=df.index)
    arrived = df["net_tf_s"].notna()
    net_tf, cpc_tf = df.loc[arrived, "net_tf_s"].mean(), df.loc[arrived, "cpc_tf_s"].mean()
    return {
        "stage": "heading",
        "n_tasks": len(df),
        "n_arrived": int(arrived.sum()),
        "net_tf_mean_s": float(net_tf),
        "cpc_tf_mean_s": float(cpc_tf),
        "cpc_tN_mean_s": float(t_n[arrived].mean()),
        "tf_ratio": float(net_tf / cpc_tf),
        "tf_ratio_paper_convention": float(net_tf / t_n[arrived].mean()),
        "tf_ratio_paper_convention_median": float((df["net_tf_s"] / t_n)[arrived].median()),
        "machine": machine(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--results", default=str(ROOT / "results"))
    ap.add_argument("--stage", choices=("sim_compare", "heading"), default="sim_compare")
    ap.add_argument("--bench", default=str(ROOT / "data/heading/bench"), help="heading plans")
    a = ap.parse_args()
    res = Path(a.results)
    if a.stage == "heading":
        out = heading(Path(a.params), res, Path(a.bench))
        (res / "metrics" / "tf_convention_heading.json").write_text(
            json.dumps(out, indent=2) + "\n"
        )
        print(json.dumps(out, indent=2))
        return
    P = benchmark_params(config.load(a.params))
    m = json.loads((res / "metrics" / "sim_compare.json").read_text())
    df = pd.read_csv(res / "tables" / "sim_compare_tasks.csv")
    if len(df) != m["n_tasks"]:
        raise ValueError(f"{len(df)} task rows against n_tasks {m['n_tasks']} in sim_compare.json")
    veh = P.vehicle.to_vehicle()
    planner = MultiPhasePlanner(veh, P.planner, P.dataset.d_tol_m, P.dataset.rate_cost_s2)

    def convention(column: str) -> dict:
        """Both ratios of the net's t_f in ``column``, over the tasks it arrived on."""
        arrived = df[column].notna().to_numpy()
        missing = []
        for i, tf_table in zip(df.loc[~arrived, "task"], df.loc[~arrived, "cpc_tf_s"], strict=True):
            traj = planner.plan(sample_task(P.seed, int(i), P.box, P.dataset.min_leg_m))
            tf = float(planned_metrics(traj, veh, P.sim.arrival_radius_m).tf_s[0])
            if abs(tf - tf_table) > 1e-6:
                raise RuntimeError(f"task {i}: replanned t_f {tf} s, the table's {tf_table} s")
            missing.append({"task": int(i), "cpc_tN_s": traj.t_final, "cpc_tf_s": tf})
        n, k = len(df), int(arrived.sum())
        tn_arrived = (n * m["cpc_tN_mean_s"] - sum(r["cpc_tN_s"] for r in missing)) / k
        net_tf = float(df.loc[arrived, column].mean())
        cpc_tf = float(df.loc[arrived, "cpc_tf_s"].mean())
        return {
            "n_tasks": n,
            "n_arrived": k,
            "net_tf_mean_s": net_tf,
            "cpc_tf_mean_s": cpc_tf,
            "cpc_tN_mean_s": tn_arrived,
            "tf_ratio": net_tf / cpc_tf,
            "tf_ratio_paper_convention": net_tf / tn_arrived,
            "not_arrived": missing,
        }

    out = {
        "terminal_hold": m["terminal_hold"],
        **convention("net_tf_s"),
        "paper": {"cpc_tN_mean_s": 1.89, "net_tf_mean_s": 1.91, "ratio": 1.91 / 1.89},
        "machine": machine(),
    }
    if "alone_tf_s" in df:  # the stage flew the hold: the paper's controller, the net alone
        out["net_alone"] = convention("alone_tf_s")
    if abs(out["tf_ratio"] - m["tf_ratio"]) > 1e-9:
        raise RuntimeError(f"table ratio {out['tf_ratio']} != sim_compare.json {m['tf_ratio']}")
    (res / "metrics" / "tf_convention.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
