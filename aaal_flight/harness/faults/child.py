"""The follower app in its own process, as on a companion computer: a frozen event loop or a
SIGKILL hits only it. Started by the runner as ``python -m aaal_flight.harness.faults child
ARGS_JSON``; it prints JSON lines (the start gate, its q changes, a self-injection, the
result) and waits for ``go`` on stdin at the start gate."""

from __future__ import annotations

import asyncio
import json
import random
import sys
import threading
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
                    elif args["fault"] == "loop_frozen_long":
                        say(injected=t)
                        freeze_long(FREEZE_LONG_S)
                    elif args["fault"] == "descent_to_floor":
                        fall_command(app)
                        say(injected=t)
            await asyncio.sleep(0.002)

    watcher = asyncio.create_task(watch_q())
    try:
        result = await app.run()
    finally:
        watcher.cancel()
    return result.as_dict()


FREEZE_LONG_S = 120.0  # loop_frozen_long: the freeze, unless the harness thaws it earlier


def freeze_long(seconds: float) -> None:
    """Block the event loop (and the control loop in it) for ``seconds``, or until the harness
    writes a line to stdin (it does once the vehicle is disarmed on the ground, so the row need
    not wait all of the freeze: what follows, the app coming back and closing its log, is then
    seen as after a real long freeze). Only this thread is blocked: the watchdog's runs on."""
    thawed = threading.Event()

    def read() -> None:
        sys.stdin.readline()
        thawed.set()

    threading.Thread(target=read, name="thaw", daemon=True).start()
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end and not thawed.is_set():
        time.sleep(0.05)


def fall_command(app) -> None:  # noqa: ANN001 - a FlightApp
    """descent_to_floor: from now on the controller commands the thrust minimum (0.08), as a
    controller or an estimate gone wrong would: the follower falls unless the supervisor
    brakes it."""
    import dataclasses

    ctl = app.controller
    step = ctl.step

    def falling(*args: Any, **kwargs: Any):  # noqa: ANN202 - Controller.step's
        cmd, rec = step(*args, **kwargs)
        return dataclasses.replace(cmd, thrust_norm=0.08), rec

    ctl.step = falling


def child_main(argv: list[str]) -> int:
    args = json.loads(argv[0])
    res = asyncio.run(_child(args))
    sys.stdout.write(json.dumps({"result": res}, default=str) + "\n")
    sys.stdout.flush()
    return 0
