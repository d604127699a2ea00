"""The follower app in its own process, as on a companion computer: a frozen event loop or a
SIGKILL hits only it. Started by the runner as ``python -m aaal_flight.harness.faults child
ARGS_JSON``; it prints JSON lines (the start gate, its q changes, a self-injection, the
result) and waits for ``go`` on stdin at the start gate."""

from __future__ import annotations

import asyncio
import json
import random
import sys
import time
from typing import Any

from aaal_flight.harness.faults.catalogue import SOURCE_FAULTS
from aaal_flight.harness.faults.injectors import FaultySource


async def _child(args: dict) -> dict:
    from aaal_flight.follower.app import FlightApp
    from aaal_flight.harness.dry_run import (
        DryRunOptions,
        carrier_config,
        carrier_path,
        flight_config,
    )

    opts = DryRunOptions(source=args["source"], omega_rad_s=args["omega_rad_s"],
                         log_dir=args["log_dir"], overrides=tuple(args["overrides"]))
    cfg = flight_config(opts, args["app_port"], args["zenoh_port"])
    traj = carrier_config(opts)

    def say(**d: Any) -> None:
        sys.stdout.write(json.dumps(d) + "\n")
        sys.stdout.flush()

    async def gate() -> None:
        say(phase="gate", t=time.monotonic())
        await asyncio.to_thread(sys.stdin.readline)

    app = FlightApp(cfg, log_dir=opts.log_dir, label=f"faults-{args['fault']}-q{args['q']}",
                    carrier_path_enu_m=carrier_path(traj), start_gate=gate)
    faulty: FaultySource | None = None
    mode = SOURCE_FAULTS.get(args["fault"])
    if mode is not None:
        faulty = FaultySource(app.source, mode, app.clock, seed=random.randrange(1 << 30),
                              plausibility=cfg.mocap.plausibility)
        app.source = faulty

    async def watch_q() -> None:
        last = None
        injected = False
        while True:
            # the controller reports q on its ticks: before the first one q is only the
            # initial value (and the loop watchdog is not armed yet)
            if app._t_landing_start is not None and app.result.ticks > 0:
                q = app.controller.q
                if q != last:
                    say(q=q, t=time.monotonic())
                    last = q
                if q == args["q"] and not injected and args["self_inject"]:
                    injected = True
                    t = time.monotonic()
                    if faulty is not None:
                        faulty.activate(app.clock())
                        say(injected=t)
                    elif args["fault"] == "loop_frozen":
                        say(injected=t)
                        time.sleep(2.0)  # the event loop (and the control loop in it) stops
            await asyncio.sleep(0.002)

    watcher = asyncio.create_task(watch_q())
    try:
        result = await app.run()
    finally:
        watcher.cancel()
    return result.as_dict()


def child_main(argv: list[str]) -> int:
    args = json.loads(argv[0])
    res = asyncio.run(_child(args))
    sys.stdout.write(json.dumps({"result": res}, default=str) + "\n")
    sys.stdout.flush()
    return 0
