"""The app ends the flight when PX4 leaves OFFBOARD by itself: PX4 then ignores its setpoints."""

from __future__ import annotations

from aaal_flight.follower.app import FlightApp
from aaal_flight.follower.config import load_flight_config
from aaal_flight.harness.dry_run import DEFAULT_CONFIG


def test_that_the_loop_ends_once_px4_stays_out_of_offboard():
    app = FlightApp(load_flight_config(DEFAULT_CONFIG))
    tel = app.link.telemetry
    tel.flight_mode = "OFFBOARD"
    assert not app._left_offboard(10.0)
    tel.flight_mode = "HOLD"  # the watchdog's hold, COM_OF_LOSS_T, or a GCS switch
    assert not app._left_offboard(10.01)  # one heartbeat's worth of doubt
    tel.flight_mode = "OFFBOARD"
    assert not app._left_offboard(10.05)  # back: the doubt restarts
    tel.flight_mode = "HOLD"
    assert not app._left_offboard(10.06)
    assert not app._left_offboard(10.15)
    assert app._left_offboard(10.17)
    assert "left offboard" in app.result.reason and "HOLD" in app.result.reason


def test_that_an_end_after_the_loop_watchdogs_hold_says_it_was_ours():
    # a starved machine: the watchdog thread held PX4; the reason must not read as PX4's
    # failsafe (before: "PX4 left offboard (mode HOLD)" alone, seen in the suite under load)
    app = FlightApp(load_flight_config(DEFAULT_CONFIG))
    app.link.telemetry.flight_mode = "OFFBOARD"
    assert not app._left_offboard(10.0)
    app.watchdog.fired = 1
    app.link.telemetry.flight_mode = "HOLD"
    assert not app._left_offboard(10.01)
    assert app._left_offboard(10.2)
    assert "left offboard (mode HOLD) after the loop watchdog's hold" in app.result.reason
    assert "0.25 s" in app.result.reason
    assert app._final_action is None  # the shutdown lands it (docs/faults.md)
