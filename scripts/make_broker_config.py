#!/usr/bin/env python3
"""Write an arena mosquitto config for the aaal ground link, with fresh credentials.

Writes into --out: mosquitto.conf, passwd (PBKDF2-SHA512 hashes, mode 0600), acl, and one
password file per account (operator.password, vehicle.password, mode 0600) for the
``ground.password_file`` setting of the vehicle and the ``--password-file`` of ``aaal ground``.
Run the broker with ``mosquitto -c OUT/mosquitto.conf``.

With TLS the plaintext listener is on loopback only (for tools on the broker's own machine): the
operator's password never crosses the arena network in clear. --bind is the arena interface's
address; all interfaces (0.0.0.0) are refused. --username-as-clientid makes every client id the
login's name, so no login can take the vehicle's id and kick it off the broker (each process
then needs its own login).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aaal_flight.ground.mosquitto import Accounts, TlsFiles, write_broker_config  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="make_broker_config.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="directory to write (created if missing)")
    p.add_argument("--port", type=int, default=1883,
                   help="plain MQTT listener port (on loopback only when TLS is given)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="the arena network interface's address to listen on (default "
                        "127.0.0.1; never 0.0.0.0)")
    p.add_argument("--username-as-clientid", action="store_true",
                   help="client id = login name: no login can take the vehicle's id")
    p.add_argument("--topic-prefix", default="aaal")
    p.add_argument("--vehicle-id", default="+",
                   help="restrict the ACL to one vehicle id (default: any)")
    p.add_argument("--operator-user", default="operator")
    p.add_argument("--vehicle-user", default="vehicle")
    p.add_argument("--tls-ca", help="CA file; with --tls-cert/--tls-key adds a TLS listener")
    p.add_argument("--tls-cert")
    p.add_argument("--tls-key")
    p.add_argument("--tls-port", type=int, default=8883)
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument("--json", action="store_true", help="print the written paths as JSON")
    args = p.parse_args(argv)

    out = Path(args.out)
    if (out / "passwd").exists() and not args.force:
        print(f"{out / 'passwd'} exists; use --force to replace the credentials",
              file=sys.stderr)
        return 1
    tls_given = [args.tls_ca, args.tls_cert, args.tls_key]
    if any(tls_given) and not all(tls_given):
        print("TLS needs all of --tls-ca, --tls-cert, --tls-key", file=sys.stderr)
        return 2
    tls = (TlsFiles(str(Path(args.tls_ca).resolve()), str(Path(args.tls_cert).resolve()),
                    str(Path(args.tls_key).resolve()), args.tls_port)
           if all(tls_given) else None)
    accounts = Accounts.fresh(args.operator_user, args.vehicle_user)
    try:
        files = write_broker_config(out, accounts, port=args.port, bind_address=args.bind,
                                    topic_prefix=args.topic_prefix, vehicle_id=args.vehicle_id,
                                    tls=tls, username_as_clientid=args.username_as_clientid)
    except ValueError as exc:
        print(f"make_broker_config.py: {exc}", file=sys.stderr)
        return 2
    secrets_written = {}
    for role, password in (("operator", accounts.operator_password),
                           ("vehicle", accounts.vehicle_password)):
        path = files.conf.parent / f"{role}.password"
        # Created 0600 before the secret goes in, so it is never readable by others.
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(password + "\n")
        secrets_written[role] = str(path)
    report = {"conf": str(files.conf), "password_file": str(files.password_file),
              "acl_file": str(files.acl_file), "operator_user": accounts.operator_user,
              "vehicle_user": accounts.vehicle_user,
              "operator_password_file": secrets_written["operator"],
              "vehicle_password_file": secrets_written["vehicle"],
              "tls": tls is not None,
              "plaintext_listener": f"{'127.0.0.1' if tls else args.bind}:{args.port}"}
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for key, value in report.items():
            print(f"{key}: {value}")
        print(f"run: mosquitto -c {files.conf}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
