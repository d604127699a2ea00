"""The fault-injection matrix (``aaal faults``): each fault injected in q = 0 and q = 1.

The package, by role:

* :mod:`.catalogue`: the rows (:class:`~.catalogue.FaultSpec`: what goes in, what must follow,
  how soon), the CI subset and a row's :class:`~.catalogue.RowResult`;
* :mod:`.judge`: a flown row judged from the app's log and the relay's view of PX4;
* :mod:`.injectors`: the pose-source wrapper and the carrier-drag rewrite;
* :mod:`.relay`: the MAVLink relay between the stub and the app;
* :mod:`.broker`: the real mosquitto that the ground-link row kills;
* :mod:`.runner`: one row flown (stub, relays, carrier, child, injection), and the matrix;
* :mod:`.child`: the follower app in its own process (``python -m aaal_flight.harness.faults
  child ARGS_JSON``).

Every row is one dry-run flight against the stub world (``python -m sim_stub run``, its own
process), with the follower app in a child process of its own (``python -m
aaal_flight.harness.faults child``) so that a frozen event loop or a SIGKILL hits only the app,
as it would on a companion computer. The faults go in through the same interfaces the real
parts use:

* **MAVLink**: a UDP relay sits between the stub follower and the app (the stub sends to the
  relay, the relay to the app). It drops all packets (link loss), drops the app's
  SET_ATTITUDE_TARGET (offboard refused), or sends PX4 a mode change as a second GCS would.
  It also *observes* the stub's HEARTBEAT / EXTENDED_SYS_STATE / LOCAL_POSITION_NED, so PX4's
  own reactions (hold, land, disarm) and the final state are timed on the wire, on the same
  monotonic clock as the app.
* **Pose source**: :class:`~.injectors.FaultySource` wraps the app's ``PoseSource`` (mocap or
  camera) and switches it off, repeats the last sample (stuck), garbles (poses metres off, put
  through the mocap source's real ``mocap.streams.ingest.PlausibilityCheck`` as garbage on the
  wire would be), delays, interrupts it, turns it into NaN, or hides the marker (camera), from
  activation on.
* **Process**: the control loop's event loop blocked for 2 s (``time.sleep`` in the child's
  event loop: the loop and everything else in that loop stop, the watchdog thread does not);
  the child killed with SIGKILL.
* **Ground link**: a real mosquitto, killed with SIGKILL.
* **Geofence**: a relay on the carrier's link shifts the carrier's position setpoints toward
  the fence (``MatrixOptions.drag_m_s``, 1.5 m/s): the carrier flies off and the follower,
  tracking it, is dragged along.

The row's injection happens when the app's controller first reports the row's q after offboard
started (the child polls ``app.controller.q`` every 2 ms and prints its q changes).
Library code: nothing here prints (but the child's JSON lines to its parent);
``aaal_flight.commands.faults`` does.
"""
