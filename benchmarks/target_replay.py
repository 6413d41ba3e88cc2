"""Open-loop replay of the network targets (``dataset.targets``: ``state`` vs ``rate_loop``).

    python benchmarks/target_replay.py [-n 40] [--every 0.25] [--horizons 0.3 0.6]

For the first ``n`` trajectories of the stored dataset (``data/cpc_dataset``), from the
plan's state every ``--every`` seconds, the simulator flies each kind of target open loop
(:func:`paperlib.dataset.pairs.replay_window`) for each horizon, and the position and
velocity errors to the plan at the end are summarised (README: Dataset, rate-loop
targets). Writes ``results/metrics/target_replay.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from paperlib import config, quad
from paperlib.dataset import read_dataset, trajectories
from paperlib.dataset.pairs import replay_window
from planner import machine

ROOT = Path(__file__).resolve().parents[1]


def stats(a: np.ndarray) -> dict[str, float]:
    q = np.quantile(a, [0.5, 0.9])
    return {"mean": float(a.mean()), "median": float(q[0]), "p90": float(q[1])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=40, help="dataset trajectories")
    ap.add_argument("--every", type=float, default=0.25, help="window start spacing, s")
    ap.add_argument("--horizons", type=float, nargs="+", default=[0.3, 0.6], help="s")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--data", default=str(ROOT / "data/cpc_dataset"))
    ap.add_argument("--out", default=str(ROOT / "results/metrics/target_replay.json"))
    a = ap.parse_args()
    P = config.load(a.params)
    veh, sim, dt = P.vehicle.to_vehicle(), P.sim, P.sim.control_period_s
    trajs = trajectories(read_dataset(a.data))
    ids = sorted(trajs)[: a.n]
    out: dict[str, object] = {"n_trajectories": len(ids), "every_s": a.every, "machine": machine()}
    for h in a.horizons:
        n = round(h / dt)
        row: dict[str, object] = {}
        for kind, replay in (("state", None), ("rate_loop", sim)):
            dp, dv = [], []
            for i in ids:
                tr = trajs[i]
                for t0 in np.arange(0.0, tr.t_final - h, a.every):
                    x, ref = replay_window(tr, float(t0), n, veh, sim, replay)
                    dp.append(np.linalg.norm(x[quad.P] - ref[quad.P]))
                    dv.append(np.linalg.norm(x[quad.V] - ref[quad.V]))
            row[kind] = {"pos_err_m": stats(np.array(dp)), "vel_err_m_s": stats(np.array(dv))}
        row["n_windows"] = len(dp)  # the same windows for both kinds
        out[f"horizon_{h:g}s"] = row
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
