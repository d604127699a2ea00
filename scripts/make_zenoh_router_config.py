#!/usr/bin/env python3
"""Write the arena Zenoh router's config with fresh logins and access control.

Writes into --out: router.json5 (router mode, explicit listeners, scouting off, user/password
authentication, access control denying by default: only the mocap bridge may publish on the
pose keys, each vehicle only on its own keys; mocap/streams/zenoh_acl.py), users.txt (Zenoh's
``user:password`` dictionary, mode 0600) and one password file per login (bridge.password,
VEHICLE.password, mode 0600) for ``[mocap.zenoh.auth] password_file``. Run the router with
``zenohd -c OUT/router.json5`` (or any Zenoh 1.x session opened in router mode on that file).
As ``make_broker_config.py`` does for mosquitto.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mocap.streams.schema import KeyConfig  # noqa: E402
from mocap.streams.zenoh_acl import RouterAccounts, dumps, router_config  # noqa: E402


def _secret_file(path: Path, text: str) -> None:
    # Created 0600 before the secret goes in, so it is never readable by others.
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="make_zenoh_router_config.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="directory to write (created if missing)")
    p.add_argument("--listen", action="append", required=True,
                   help="endpoint on the arena interface, e.g. tcp/192.0.2.10:7447 (repeatable;"
                        " never 0.0.0.0)")
    p.add_argument("--bridge-user", default="mocap-bridge")
    p.add_argument("--vehicle", action="append", default=[],
                   help="a vehicle id, which is also its login (repeatable; default follower1)")
    p.add_argument("--pose-prefix", default=KeyConfig().prefix)
    p.add_argument("--pose-suffix", default=KeyConfig().suffix)
    p.add_argument("--vehicle-prefix", default="aaal/vehicle")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument("--json", action="store_true", help="print the written paths as JSON")
    args = p.parse_args(argv)

    out = Path(args.out)
    users_file = out / "users.txt"
    if users_file.exists() and not args.force:
        print(f"{users_file} exists; use --force to replace the logins", file=sys.stderr)
        return 1
    try:
        accounts = RouterAccounts(
            args.bridge_user, secrets.token_urlsafe(24),
            tuple((v, secrets.token_urlsafe(24)) for v in (args.vehicle or ["follower1"])))
        keys = KeyConfig(prefix=args.pose_prefix, suffix=args.pose_suffix)
        cfg = router_config(accounts, listen=tuple(args.listen),
                            dictionary_file=str(users_file.resolve()), keys=keys,
                            vehicle_prefix=args.vehicle_prefix)
    except ValueError as exc:
        print(f"make_zenoh_router_config.py: {exc}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    _secret_file(users_file, accounts.dictionary())
    conf = out / "router.json5"
    conf.write_text(dumps(cfg))
    password_files = {}
    for user, password in ((accounts.bridge_user, accounts.bridge_password), *accounts.vehicles):
        path = out / f"{user}.password"
        _secret_file(path, password + "\n")
        password_files[user] = str(path)
    report = {"conf": str(conf), "dictionary_file": str(users_file),
              "listen": list(args.listen), "bridge_user": accounts.bridge_user,
              "vehicles": [v for v, _ in accounts.vehicles], "password_files": password_files}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for key, value in report.items():
            print(f"{key}: {value}")
        print(f"run: zenohd -c {conf}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
