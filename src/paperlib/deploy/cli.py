"""Command line of the deploy script (``python -m paperlib.deploy``)."""

from __future__ import annotations

import argparse
import logging
from typing import Any

from paperlib import config
from paperlib.deploy.failsafe import check_track
from paperlib.deploy.runner import Deployment
from paperlib.deploy.settings import load_settings
from paperlib.deploy.track import load_track


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m paperlib.deploy",
        description="Fly the trained WN&CNet on a MAVLink vehicle (PX4 offboard / ArduPilot "
        "GUIDED_NOGPS) through a track; writes a Parquet flight log.",
    )
    ap.add_argument("--model", default="models", help="models/ directory or a .ckpt file")
    ap.add_argument("--track", default="single", help="track7 | single | a track YAML file")
    ap.add_argument(
        "--params",
        default="params.yaml",
        help="vehicle, hold, tracking (params.yaml)",
    )
    ap.add_argument("--settings", default=None, help="deploy settings YAML (any subset of keys)")
    ap.add_argument("--url", default=None, help="udpin:HOST:PORT, udpout:..., /dev/ttyACM0:921600")
    ap.add_argument("--autopilot", default=None, choices=["px4", "ardupilot"])
    ap.add_argument(
        "--strategy",
        default=None,
        choices=["stop_and_go", "transition"],
        help="waypoint switching (default stop_and_go; transition = paper's MINCO phase)",
    )
    ap.add_argument("--rate-hz", type=float, default=None, help="control rate (default 100)")
    ap.add_argument("--hover-throttle", type=float, default=None, help="throttle at hover, 0..1")
    ap.add_argument("--max-time", type=float, default=None, help="flight (or dry run) time limit")
    ap.add_argument("--dry-run", action="store_true", help="run everything, send no commands")
    ap.add_argument(
        "--sitl",
        action="store_true",
        help="fly the simulated vehicle (paperlib-sitl in this process, UDP loopback) in "
        "lockstep: simulated time, repeatable, the flight of paperlib.sim (--url ignored)",
    )
    ap.add_argument("--log", default="results/flights/deploy.parquet", help="flight log path")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run the deploy script; returns the exit code of the run's end reason."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    overrides: dict[str, Any] = {
        k: v
        for k, v in {
            "url": args.url,
            "autopilot": args.autopilot,
            "strategy": args.strategy,
            "rate_hz": args.rate_hz,
            "hover_throttle": args.hover_throttle,
            "max_time_s": args.max_time,
        }.items()
        if v is not None
    }
    if args.dry_run:
        overrides["dry_run"] = True
    try:
        settings = load_settings(args.settings, **overrides)
        track = load_track(args.track)
        check_track(track, settings)
        P = config.load(args.params)
        vehicle = P.vehicle.to_vehicle()
        from paperlib.policy.export import load_policy  # torch: not needed for --help

        policy, ck = load_policy(args.model)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    delay_s = float(ck["meta"].get("delay_s", 0.0))
    if args.sitl:
        from paperlib.deploy.sitl import SitlConfig, fly_lockstep

        cfg = SitlConfig(
            autopilot=settings.autopilot,
            latency_s=delay_s,
            hover_throttle=settings.hover_throttle,
            start=tuple(track.start),
        )
        out, sitl = fly_lockstep(
            settings,
            policy,
            vehicle,
            track,
            P.sim,
            cfg,
            delay_s=delay_s,
            log_path=args.log,
            params=P,
        )
        for t, event in sitl.events:
            print(f"vehicle {t:8.3f} s  {event}")
    else:
        dep = Deployment(
            settings, policy, vehicle, track, delay_s=delay_s, log_path=args.log, params=P
        )
        out = dep.run()
    s = out.summary
    print(f"{out.reason.name} (exit {out.exit_code}): {out.message}")
    if "loop_rate_hz" in s:
        print(
            f"loop {s['loop_rate_hz']:.1f} Hz, jitter std {s['jitter_std_s'] * 1e3:.2f} ms, "
            f"p99 {s['jitter_p99_s'] * 1e3:.2f} ms; log {args.log}"
        )
    if s.get("behind_schedule"):
        print(f"warning: {s['behind_schedule']}")
    return out.exit_code
