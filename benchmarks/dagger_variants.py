"""Variants of the final net, against it, on the held-out tasks (README: Results).

    python benchmarks/dagger_variants.py braking --radius 3.0      # ~12 min here
    python benchmarks/dagger_variants.py approach --radius 2.0     # ~30 min here
    python benchmarks/dagger_variants.py aggregate --hidden 256,256,256   # ~1 h here

``braking``: a fourth DAgger round whose visits come only from the braking phase. The
final net (``models/``) flies the first ``dagger.n_tasks`` dataset tasks alone;
``--per-flight`` visits per flight are drawn among the instants after wp1 was passed
(as :func:`paperlib.dagger.relabel.visited_states` decides it) and within ``--radius`` of
wp2, up to 0.3 s after the arrival; the planner relabels them (``plan_visits``, resumable
under ``--work``) and the net is fine-tuned from its weights on all pairs, like a round.

``approach``: the same, with the visits drawn on the first approach to wp1 instead: the
instants within ``--radius`` of wp1 up to the flight's first closest approach (the first
local minimum of the distance below 1.5 m), wp1 not yet passed. A first approach that
misses the pass radius makes the switched net turn back for wp1 (a loop; README: Results,
where the mean t_f goes), so these visits aim at the pass itself.

``aggregate``: a net of ``--hidden`` widths trained from scratch (``train`` settings) on
the dataset's pairs and every round's relabelled pairs under ``data/dagger`` together.

Both fly the ``sim_compare`` tasks through :func:`run_sim_compare` (with the hold, and the
net alone), and the baseline net too, and paper Table II's track with the transition.
Writes ``results/metrics/dagger_variants_<variant>.json``; the nets go under ``--work``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from paperlib import config, quad
from paperlib.dagger import relabel as rl
from paperlib.dagger.stage import _tasks, fly, plan_visits
from paperlib.dataset.tasks import split_tasks
from paperlib.evaluation.multi_waypoint import fly_transition
from paperlib.evaluation.sim_compare import run_sim_compare
from paperlib.evaluation.tracks import track7_task
from paperlib.policy.export import load_policy
from paperlib.policy.passing import passed_along
from paperlib.policy.stage import CHECKPOINT, configs, export_model, load_pairs, switch_radius
from paperlib.policy.train import load_checkpoint, train
from planner import machine
from wp1_loops import first_approach, loop_stats

ROOT = Path(__file__).resolve().parents[1]
STREAM_BRAKING = 99  #: RNG stream of the braking-phase draws (not used by the pipeline)
STREAM_APPROACH = 98  #: RNG stream of the wp1-approach draws (not used by the pipeline)
KEYS = ("success_rate", "hover_held_rate", "wp1_within_rate", "arrival_rate", "tf_ratio")


def phase_visits(
    P: config.Params, model, ids: list[int], phase: str, radius: float, per: int
) -> list:
    """Visits of the net's flights in one phase: ``braking`` (wp1 passed, within ``radius``
    of wp2, up to 0.3 s after the arrival) or ``approach`` (within ``radius`` of wp1, up to
    the first closest approach, not yet passed)."""
    res, fm, wp1, wp2, _ = fly(P, model, ids)
    rate = rl.planner_rate_bound(P)
    stream = STREAM_BRAKING if phase == "braking" else STREAM_APPROACH
    out = []
    for b, task in enumerate(ids):
        t_end = fm.tf_s[b] + 0.3 if np.isfinite(fm.tf_s[b]) else res.t[-1]
        p = res.x[b, : int(np.searchsorted(res.t, t_end, side="right")), quad.P]
        d1 = np.linalg.norm(p - wp1[b], axis=-1)
        passed = passed_along(d1, P.train.pass_radius_m)
        closest = np.minimum.accumulate(d1)
        if phase == "braking":
            cand = np.where(passed & (np.linalg.norm(p - wp2[b], axis=-1) <= radius))[0]
        else:
            upto = np.arange(len(d1)) <= first_approach(d1)
            cand = np.where(~passed & upto & (d1 <= radius))[0]
        rng = np.random.default_rng([P.seed, stream, int(task)])
        for k in np.sort(rng.choice(cand, size=min(per, len(cand)), replace=False)):
            x = res.x[b, k].copy()
            if not np.all(np.isfinite(x)):
                continue
            x[quad.Q] /= np.linalg.norm(x[quad.Q])
            x[quad.W] = np.clip(x[quad.W], -rate, rate)
            v = rl.Visit(
                int(task), float(res.t[k]), x, wp1[b], wp2[b], bool(passed[k]), None, closest[k]
            )
            out.append(v)
    return out


def all_pairs(P: config.Params, data: Path, dagger: Path, extra: list) -> tuple[np.ndarray, ...]:
    """Training and validation pairs: the dataset's, every round's, and ``extra`` chunks
    ``(inputs, targets, per-visit log)``; a visit's pairs go to its task's split."""
    is_val = split_tasks(P.seed, P.dataset.n_tasks, P.dataset.val_fraction)
    ti, to = load_pairs(data / "pairs" / "train.parquet", pass_radius_m=switch_radius(P))
    vi, vo = load_pairs(data / "pairs" / "val.parquet", pass_radius_m=switch_radius(P))
    parts = [(ti, to, np.zeros(len(ti), bool)), (vi, vo, np.ones(len(vi), bool))]
    for path in sorted(dagger.glob("round_*/*/chunk_*.npz")):
        with np.load(path) as z:
            rows = np.repeat(is_val[z["log_task"]], z["log_n_pairs"])
            parts.append((z["inputs"], z["targets"], rows))
    for di, do, log in extra:
        parts.append((di, do, np.repeat(is_val[log["task"].to_numpy()], log["n_pairs"])))
    cat = [np.concatenate(a).astype(np.float32) for a in zip(*parts, strict=True)]
    xi, yo, val = cat[0], cat[1], cat[2].astype(bool)
    return xi[~val], yo[~val], xi[val], yo[val]


def evaluate(P: config.Params, bench: Path, model_dir: Path) -> dict:
    """``sim_compare`` numbers (with the hold, and alone) and the track7 waypoint errors."""
    with tempfile.TemporaryDirectory() as tmp:
        m = run_sim_compare(P, bench, model_dir, tmp)
    policy, ck = load_policy(model_dir)
    sp = P.sim.with_delay(ck["meta"]["delay_s"])
    f, _ = fly_transition(policy, track7_task(), P, sp, P.multi_waypoint.t_max_s)
    return {
        "with_hold": {k: (m if m["terminal_hold"] else m["with_hold"])[k] for k in KEYS},
        "alone": {k: (m["net_alone"] if m["terminal_hold"] else m)[k] for k in KEYS},
        "track7_errors_m": f.errors_m.tolist(),
        "track7_emax_m": f.emax_m,
        "track7_tf_s": float(f.tf_s),
        "wp1_loops": loop_stats(P, bench, model_dir),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variant", choices=("braking", "approach", "aggregate"))
    ap.add_argument(
        "--radius", type=float, default=3.0, help="braking, approach: visits this near wp2, wp1"
    )
    ap.add_argument(
        "--per-flight", type=int, default=2, help="braking, approach: visits per flight"
    )
    ap.add_argument("--hidden", default="256,256,256", help="aggregate: hidden widths")
    ap.add_argument("--model", default=str(ROOT / "models"), help="the baseline net")
    ap.add_argument("--data", default=str(ROOT / "data/cpc_dataset"))
    ap.add_argument("--dagger", default=str(ROOT / "data/dagger"))
    ap.add_argument("--bench", default=str(ROOT / "data/sim_compare"), help="planned tasks")
    ap.add_argument("--work", default=str(ROOT / "data/dagger_variants"))
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--out", default=None, help="default results/metrics/dagger_variants_*")
    a = ap.parse_args()
    P = config.load(a.params)
    data, dagger, bench = Path(a.data), Path(a.dagger), Path(a.bench)
    base, ck = load_checkpoint(Path(a.model) / CHECKPOINT)
    net, cfg = configs(P)
    if a.variant in ("braking", "approach"):
        name = f"{a.variant}_r{a.radius:g}"
        work = Path(a.work) / name
        visits = phase_visits(P, base, _tasks(P, data), a.variant, a.radius, a.per_flight)
        di, do, log = plan_visits(P, visits, work / "plans")
        ti, to, vi, vo = all_pairs(P, data, dagger, [(di, do, log)])
        cfg = replace(cfg, epochs=P.dagger.epochs, lr=P.dagger.lr)
        result = train(ti, to, vi, vo, net, cfg, init=base)
        setup = {"radius_m": a.radius, "visits": len(log), "new_pairs": len(di)}
    else:
        hidden = tuple(int(h) for h in a.hidden.split(","))
        name = "aggregate_" + "x".join(map(str, hidden))
        work = Path(a.work) / name
        ti, to, vi, vo = all_pairs(P, data, dagger, [])
        result = train(ti, to, vi, vo, replace(net, hidden=hidden), cfg)
        setup = {"hidden": list(hidden)}
    export_model(result.model, work / "models", dict(ck["meta"]), vi[:2000])
    out = {
        "variant": name,
        **setup,
        "train_pairs": len(ti),
        "val_pairs": len(vi),
        "val_loss_best": result.best_val_loss,
        "best_epoch": result.best_epoch,
        "train_wall_s": float(result.history["wall_s"].iloc[-1]),
        "variant_net": evaluate(P, bench, work / "models"),
        "baseline_net": evaluate(P, bench, Path(a.model)),
        "machine": machine(),
    }
    path = Path(a.out or ROOT / f"results/metrics/dagger_variants_{name}.json")
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
