"""``aaal ground``: the operator console (live telemetry lines, typed commands)."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import sys

from aaal_flight.ground.config import GroundLinkConfig, TlsConfig
from mocap.base.tomlconf import apply_overrides, build, read_toml


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser(
        "ground", help="operator console: watch telemetry, send commands over MQTT",
        description="Operator console of the ground link. Shows the vehicle's telemetry, "
                    "events and acks; type start, hold, abort, land, disarm, kill (then "
                    "'confirm TOKEN'), help, quit. Reads commands from stdin, so it can be "
                    "scripted: echo hold | aaal ground ... If the broker is not up yet or "
                    "drops the connection, the console keeps retrying (backoff "
                    "reconnect_min_s..reconnect_max_s of [ground]) and says so; a command "
                    "typed while the link is down (before the first connection too) is "
                    "reported NOT SENT, never sent late, and quit works at any time. When "
                    "stdin is not a terminal (a pipe, a script) it is read from the first "
                    "connection on instead, so piped commands wait for the broker, for at "
                    "most --connect-timeout-s. A broker that refuses the credentials, or "
                    "none reached in that time, ends it with exit code 1.")
    p.add_argument("--config", help="TOML file with a [ground] table (or a bare one)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a [ground] key, e.g. --set port=18830")
    p.add_argument("--host")
    p.add_argument("--port", type=int)
    p.add_argument("--vehicle-id")
    p.add_argument("--user", default="operator", help="broker account (default: operator)")
    p.add_argument("--password-file", help="file holding the operator password; otherwise "
                                           "$AAAL_MQTT_PASSWORD")
    p.add_argument("--tls-ca", help="CA file: connect with TLS")
    p.add_argument("--seq-start", type=int, default=1,
                   help="first command sequence number of this console session (default 1: "
                        "each console draws a new session nonce, so a restart starts afresh)")
    p.add_argument("--every-s", type=float, default=0.5,
                   help="show at most one telemetry line per this many seconds")
    p.add_argument("--linger-s", type=float, default=1.0,
                   help="after stdin ends, wait this long for acks before leaving")
    p.add_argument("--connect-timeout-s", type=float, default=30.0,
                   help="stdin not a terminal only: exit 1 if no broker is reached within "
                        "this many seconds of start (default 30; 0 waits for ever). Piped "
                        "commands are held until the first connection; at a terminal they "
                        "are refused (NOT SENT) until then and the console waits for ever")
    p.add_argument("--json", action="store_true", help="print every message as a JSON line")
    p.set_defaults(func=run)


def config_from_args(args: argparse.Namespace) -> GroundLinkConfig:
    table: dict = {}
    source = "<defaults>"
    if args.config:
        raw = read_toml(args.config)
        table = dict(raw.get("ground", raw))
        source = args.config
    table = apply_overrides(table, args.set)
    cfg = build(GroundLinkConfig, table, source=source)
    changes: dict = {"username": args.user}
    if args.host:
        changes["host"] = args.host
    if args.port:
        changes["port"] = args.port
    if args.vehicle_id:
        changes["vehicle_id"] = args.vehicle_id
    if args.password_file:
        changes["password_file"] = args.password_file
    if args.tls_ca:
        changes["tls"] = TlsConfig(enabled=True, ca_file=args.tls_ca)
    return dataclasses.replace(cfg, **changes)


def run(args: argparse.Namespace) -> int:
    import aiomqtt

    from aaal_flight.ground.console import (
        ConsoleCore,
        NeverConnectedError,
        run_console,
        stdin_lines,
    )
    from aaal_flight.ground.reconnect import refused_for_good

    cfg = config_from_args(args)
    core = ConsoleCore(first_seq=args.seq_start, telemetry_every_s=args.every_s, as_json=args.json)

    def out(line: str) -> None:
        print(line, flush=True)

    # A terminal is an operator: a command typed before the first connection is answered NOT
    # SENT like one typed during an outage (it would reach the vehicle whenever the broker
    # came up, on a state nobody chose it for), and quit works before it. A pipe is a script
    # that expects its commands to wait for the broker, but not for ever.
    hold = not sys.stdin.isatty()
    timeout = args.connect_timeout_s if hold and args.connect_timeout_s > 0 else None
    try:
        return asyncio.run(run_console(cfg, core, stdin_lines(), out, linger_s=args.linger_s,
                                       hold_lines_until_connected=hold,
                                       connect_timeout_s=timeout))
    except NeverConnectedError as exc:
        print(f"aaal ground: {exc}; giving up (--connect-timeout-s; stdin is not a terminal, "
              f"so its commands were not read and nothing was sent)", file=sys.stderr)
        return 1
    except aiomqtt.MqttError as exc:
        # run_console retries everything else, so this is the broker refusing us for good.
        where = "--password-file" + (f" or ${cfg.password_env}" if cfg.password_env else "")
        hint = f" (check --user {cfg.username!r} and {where})" if refused_for_good(exc) else ""
        print(f"aaal ground: broker {cfg.host}:{cfg.port} refused the connection: {exc}{hint}",
              file=sys.stderr)
        return 1
