"""``python -m sim_stub`` / ``aaal-stub``: run stub PX4 vehicles, or measure the link latency.

    aaal-stub [run] --vehicles 2 --base-port 14540     # follower → 14540, carrier → 14541
    aaal-stub latency --count 500 --rate 100 --json    # set_attitude → stub latency
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import signal
import sys
import time


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {value!r} is not a number") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="aaal-stub", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command")
    r = sub.add_parser("run", help="run the stub vehicles until interrupted (the default)")
    r.add_argument("--config", default=None, metavar="FILE",
                   help="stub world TOML (vehicles, physics_hz, [mocap], [camera]); "
                        "replaces the vehicle and stream flags")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a --config value, e.g. mocap.latency_s=0.02")
    r.add_argument("--vehicles", type=int, choices=(1, 2), default=2,
                   help="1: follower only; 2: follower (system 1) and carrier (system 2)")
    r.add_argument("--base-port", type=int, default=14540,
                   help="UDP port the follower sends to (MAVSDK: udpin://127.0.0.1:PORT); "
                        "the carrier uses PORT+1")
    r.add_argument("--host", default="127.0.0.1", help="host the ground side runs on")
    r.add_argument("--physics-hz", type=float, default=200.0)
    r.add_argument("--ulog-dir", default=None, metavar="DIR",
                   help="write each vehicle's own ULog to DIR/<name>.ulg (PX4's log format: "
                        "attitude, attitude setpoint, local position, status, events)")
    r.add_argument("--gps", action="store_true",
                   help="GPS-equipped vehicles (outdoor tests); default: an indoor PX4 without "
                        "GNSS, positioned only by the external vision it receives")
    r.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="PX4 parameter override for every vehicle (repeatable)")
    r.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0: never)")
    r.add_argument("--zenoh", choices=("off", "peer"), default="peer",
                   help="publish true poses (and frames) on Zenoh")
    r.add_argument("--zenoh-listen", type=int, default=None, metavar="PORT",
                   help="listen on tcp/127.0.0.1:PORT (scouting off)")
    r.add_argument("--zenoh-connect", type=int, action="append", default=[], metavar="PORT",
                   help="connect to tcp/127.0.0.1:PORT (scouting off; repeatable)")
    r.add_argument("--mocap-rate", type=float, default=100.0, help="pose rate, Hz (0: off)")
    r.add_argument("--mocap-latency-ms", type=float, default=5.0)
    r.add_argument("--mocap-noise-m", type=float, default=0.0)
    r.add_argument("--mocap-att-noise-rad", type=float, default=0.0)
    r.add_argument("--mocap-dropout", type=float, default=0.0, help="probability per sample")
    r.add_argument("--camera-rate", type=float, default=0.0, help="rendered frames, Hz (0: off)")
    r.add_argument("--camera-latency-ms", type=float, default=0.0,
                   help="capture → publication of each frame (it keeps its capture time)")
    r.add_argument("--json", action="store_true", help="print start-up and final stats as JSON")
    r.set_defaults(func=run)
    lat = sub.add_parser("latency", help="measure MAVSDK set_attitude → stub receive latency")
    lat.add_argument("--count", type=int, default=500)
    lat.add_argument("--rate", type=float, default=100.0, help="setpoint rate, Hz")
    lat.add_argument("--json", action="store_true")
    lat.set_defaults(func=latency)
    return p


def _stub_config(args):
    """The world's configuration: the TOML file (with --set), or the flags."""
    from sim_stub.stub_config import StubConfig, load_stub_config
    from sim_stub.vehicle_config import default_configs
    from sim_stub.world_streams import CameraStreamConfig, PoseStreamConfig

    if args.config is not None:
        return load_stub_config(args.config, args.set)
    cfgs = default_configs(args.vehicles, args.base_port)
    return StubConfig(
        physics_hz=args.physics_hz,
        vehicles=tuple(dataclasses.replace(c, gcs_host=args.host, gps=args.gps,
                                           param_overrides=tuple(args.param)) for c in cfgs),
        mocap=PoseStreamConfig(rate_hz=args.mocap_rate, latency_s=args.mocap_latency_ms / 1e3,
                               position_noise_m=args.mocap_noise_m,
                               attitude_noise_rad=args.mocap_att_noise_rad,
                               dropout_prob=args.mocap_dropout),
        camera=CameraStreamConfig(rate_hz=args.camera_rate,
                                  latency_s=args.camera_latency_ms / 1e3))


async def _run(args, cfg) -> dict:
    from sim_stub.world import StubWorld
    from sim_stub.world_streams import ZenohStreams

    world = StubWorld(list(cfg.vehicles), physics_hz=cfg.physics_hz, ulog_dir=args.ulog_dir)
    session = None
    await world.start()
    try:
        if args.zenoh != "off":
            from mocap.streams.zenoh_io import ZenohConfig, loopback_config, open_session
            zcfg = (loopback_config(listen_port=args.zenoh_listen,
                                    connect_ports=args.zenoh_connect)
                    if args.zenoh_listen is not None or args.zenoh_connect else ZenohConfig())
            session = open_session(zcfg)
            names = [v.cfg.name for v in world.vehicles]
            bodies = names + (["pad"] if "carrier" in names else [])
            world.streams = ZenohStreams(session, bodies, cfg.mocap, cfg.camera)
        info = [{"name": v.cfg.name, "system_id": v.cfg.system_id,
                 "sends_to": f"{v.cfg.gcs_host}:{v.cfg.gcs_port}", "stub_port": v.port,
                 "mavsdk_url": v.mavsdk_url, "gps": v.cfg.gps} for v in world.vehicles]
        if args.json:
            print(json.dumps({"started": info}), flush=True)
        else:
            for i in info:
                print(f"{i['name']}: system {i['system_id']}, sends to {i['sends_to']} "
                      f"(MAVSDK: {i['mavsdk_url']}), stub port {i['stub_port']}", flush=True)
        t_end = time.monotonic() + args.duration if args.duration > 0 else None
        # SIGINT/SIGTERM end the run like the duration does, so the final stats are printed
        # (the dry run and the fault matrix read the vehicles' last modes and crashes there)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, stop.set)
        while (t_end is None or time.monotonic() < t_end) and not stop.is_set():
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 0.2)
    finally:
        if world.streams is not None:
            world.streams.close()
        await world.stop()
        if session is not None:
            session.close()
    return {"vehicles": [{
        "name": v.cfg.name, "mode": v.sim.mode.name, "armed": v.sim.armed,
        "crashed": v.sim.crashed, "received": dict(v.recorder.counts),
        "events": [dataclasses.asdict(e) for e in v.sim.events]} for v in world.vehicles],
        "overruns": world.overruns, "dropped_s": round(world.dropped_s, 3)}


def run(args) -> int:
    from mocap.base.tomlconf import ConfigError
    try:
        cfg = _stub_config(args)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"aaal-stub run: configuration error: {exc}", file=sys.stderr)
        return 2
    try:
        stats = asyncio.run(_run(args, cfg))
    except KeyboardInterrupt:
        return 130
    if args.json:
        print(json.dumps(stats))
    else:
        for v in stats["vehicles"]:
            print(f"{v['name']}: {v['mode']}, armed={v['armed']}, crashed={v['crashed']}, "
                  f"{sum(v['received'].values())} messages received")
    return 0


def latency(args) -> int:
    from sim_stub.latency import measure_set_attitude_latency
    res = asyncio.run(measure_set_attitude_latency(args.count, args.rate))
    if args.json:
        print(json.dumps(dataclasses.asdict(res)))
    else:
        print(f"set_attitude → stub: median {res.median_ms:.2f} ms, p99 {res.p99_ms:.2f} ms, "
              f"max {res.max_ms:.2f} ms ({res.matched}/{res.sent} matched at {res.rate_hz} Hz)")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or (argv[0].startswith("-") and argv[0] not in ("-h", "--help")):
        argv = ["run", *argv]
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
