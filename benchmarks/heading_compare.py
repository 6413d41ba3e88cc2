"""Two runs of the heading stage compared task by task on the same held-out heading tasks.

    python benchmarks/heading_compare.py RUN_DIR BASE_DIR --what "..." --out FILE

Each directory is the ``results_dir`` of one :func:`paperlib.evaluation.heading.run_heading`
(``07_heading.ipynb -p results_dir ...``): its ``metrics/heading.json`` and
``tables/heading_tasks.csv``. Both must fly the same held-out tasks (same ``heading``
seed and count, same planner: the held-out plans ignore the training-plan options), so
the difference is paired: the tasks that succeed in one run only (with the exact
two-sided McNemar p-value), and the paired change of the wp1 heading error (median,
Wilcoxon signed-rank p-value), beside each run's stage metrics. Writes ``--out``
(README: Headings).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

KEYS = (
    "success_rate",
    "wp1_heading_err_deg_mean",
    "wp2_heading_err_deg_mean",
    "tf_ratio",
    "tf_ratio_median",
    "net_wp1_err_mean_m",
    "arrival_rate",
    "dataset_n_tasks",
    "dataset_n_solved",
    "dataset_tf_mean_s",
    "n_train_pairs",
    "train_val_loss_best",
    "free_pairs",
    "dagger_rounds",
)


def read_run(d: Path) -> tuple[dict[str, Any], pd.DataFrame]:
    """(metrics/heading.json, tables/heading_tasks.csv indexed by task) of one run."""
    m = json.loads((d / "metrics" / "heading.json").read_text())
    df = pd.read_csv(d / "tables" / "heading_tasks.csv").set_index("task")
    return m, df


def summary(m: dict[str, Any], df: pd.DataFrame) -> dict[str, Any]:
    """The stage metrics compared, plus the wp1 heading error's median and tail."""
    e1 = df["net_wp1_heading_err_deg"]
    out = {k: m.get(k) for k in KEYS}
    out |= {
        "wp1_heading_err_deg_median": float(e1.median()),
        "wp1_heading_over_20_deg": int((e1 > 20).sum()),
        "bc_success_rate": m.get("bc", {}).get("success_rate"),
        "net_alone_success_rate": m.get("net_alone", {}).get("success_rate"),
    }
    return out


def compare(run: pd.DataFrame, base: pd.DataFrame) -> dict[str, Any]:
    """Paired differences on the tasks both runs flew; ValueError if they flew others."""
    if not run.index.equals(base.index):
        raise ValueError(
            "the two runs flew different held-out tasks "
            f"({len(run)} and {len(base)}; same heading.task_seed and eval_n_tasks?)"
        )
    for col in ("psi_wp1_deg", "psi_wp2_deg", "cpc_tf_s"):
        if not np.allclose(run[col], base[col], rtol=0, atol=1e-9):
            raise ValueError(f"the two runs' held-out tasks differ in {col}")
    s_run, s_base = run["success"].astype(bool), base["success"].astype(bool)
    only_run, only_base = int((s_run & ~s_base).sum()), int((~s_run & s_base).sum())
    n_disc = only_run + only_base
    p_mcnemar = stats.binomtest(only_run, n_disc, 0.5).pvalue if n_disc else 1.0
    d = run["net_wp1_heading_err_deg"] - base["net_wp1_heading_err_deg"]
    return {
        "n_tasks": len(run),
        "success_both": int((s_run & s_base).sum()),
        "success_run_only": only_run,
        "success_base_only": only_base,
        "mcnemar_p": float(p_mcnemar),
        "wp1_heading_err_change_deg_median": float(d.median()),
        "wp1_heading_err_change_deg_mean": float(d.mean()),
        "wp1_heading_err_lower_in_run": int((d < 0).sum()),
        "wilcoxon_p": float(stats.wilcoxon(d).pvalue) if d.any() else 1.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="results_dir of the variant")
    ap.add_argument("base", type=Path, help="results_dir of the run it is compared with")
    ap.add_argument("--what", required=True, help="what the two runs are, and how they ran")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    (m_run, df_run), (m_base, df_base) = read_run(a.run), read_run(a.base)
    res = {
        "what": a.what,
        "run": summary(m_run, df_run),
        "base": summary(m_base, df_base),
        "paired": compare(df_run, df_base),
    }
    a.out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
