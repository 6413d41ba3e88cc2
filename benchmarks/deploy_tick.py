"""Compute time of one deploy-loop tick against the 10 ms period of 100 Hz.

    python benchmarks/deploy_tick.py [--model models] [--track single] [--strategy stop_and_go]
                                     [--hold] [--out results/metrics/deploy_tick.json]

Flies the track with the trained net (and the terminal hold where params.yaml enables it
or ``--hold`` is given) over MAVLink in lockstep (``paperlib-deploy --sitl``), so no tick
is late and the loop's own compute time is what is measured, and times the two
single-vehicle calls a tick may make: the net, and one RK4 step of ``paperlib.quad`` (the
hold's delay predictor runs ``delay / period`` commands x 2 substeps of it every tick).
Writes ``--out``. Needs ``models/`` (dvc repro dagger). One thread.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from inference import latency
from paperlib import config, quad
from paperlib.deploy.settings import settings_from
from paperlib.deploy.sitl import SitlConfig, fly_lockstep
from paperlib.deploy.track import load_track
from paperlib.policy.export import load_policy
from planner import machine

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT / "models"))
    ap.add_argument("--track", default="single", help="track7 | single | a track YAML file")
    ap.add_argument("--strategy", default="stop_and_go", help="stop_and_go | transition")
    ap.add_argument("--params", default=str(ROOT / "params.yaml"))
    ap.add_argument("--hold", action="store_true", help="enable the terminal hold")
    ap.add_argument("--out", default=str(ROOT / "results" / "metrics" / "deploy_tick.json"))
    args = ap.parse_args()

    P = config.load(args.params)
    if args.hold:
        P = P.model_copy(update={"hold": P.hold.model_copy(update={"enabled": True})})
    veh = P.vehicle.to_vehicle()
    policy, ck = load_policy(args.model)
    delay_s = float(ck["meta"].get("delay_s", 0.0))
    track = load_track(args.track)
    # A wide fence: the nets regenerated so far overshoot track7's waypoint 2 past the room.
    settings = settings_from(strategy=args.strategy, geofence_margin_m=1.5, max_time_s=20.0)
    cfg = SitlConfig(latency_s=delay_s, start=tuple(track.start))
    out, _ = fly_lockstep(settings, policy, veh, track, P.sim, cfg, delay_s=delay_s, params=P)
    s = out.summary

    x = np.zeros((1, quad.NX))
    x[0, 6] = 1.0
    u = np.array([[veh.hover_thrust_N, 0.0, 0.0, 0.0]])
    obs = np.zeros((1, len(policy.in_mean)), dtype=np.float32)
    rk4_us = float(np.median(latency(lambda x: quad.rk4_numpy(x, u, 0.005, veh), x, 2000)))
    net_us = float(np.median(latency(policy, obs, 2000)))
    # TrackingController.predict: n_pred past commands, 2 RK4 substeps each.
    n_pred = round(P.tracking.delay_s / P.sim.control_period_s) if P.tracking.predict_delay else 0
    result = {
        "machine": machine(),
        "track": args.track,
        "strategy": args.strategy,
        "hold": P.hold.enabled,
        "reason": s["reason"],
        "n_ticks": s["n_ticks"],
        "period_target_s": s["period_target_s"],
        "compute_mean_s": s["compute_mean_s"],
        "compute_p95_s": s["compute_p95_s"],
        "compute_max_s": s["compute_max_s"],
        "waypoint_error_m": s["waypoint_error_m"],
        "net_single_sample_us": net_us,
        "rk4_single_vehicle_us": rk4_us,
        "hold_predictor_rk4_steps_per_tick": 2 * n_pred,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
