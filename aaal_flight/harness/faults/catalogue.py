"""The fault matrix's rows: each fault, the action that must follow and its time bound.

A row is one :class:`FaultSpec` flown in one logic state ``q``; its outcome is a
:class:`RowResult`. Bounds: docs/faults.md ("The matrix").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class FaultSpec:
    """One fault: where it goes in, what must follow and how soon (from the injection)."""

    name: str
    description: str
    expected_action: str  # what the table says
    accept: tuple[str, ...]  # observation labels that count as the expected action
    bound_s: float  # the time the first accepted observation may take
    end_states: tuple[str, ...] = ("disarmed_on_ground", "holding")
    source: str = "mocap"
    avoid: tuple[str, ...] = ()  # observation labels that must never appear
    qs: tuple[int, ...] = (0, 1)  # the logic states the flight passes through


FAULTS: tuple[FaultSpec, ...] = (
    FaultSpec("mocap_off", "mocap stream stops (no more carrier poses)",
              "LAND (POSE_LOST after pose_abort_s = 0.5 s)", ("app:POSE_LOST",), 0.65),
    FaultSpec("mocap_stuck", "mocap repeats its last sample (same capture time)",
              "LAND (POSE_LOST: the capture time does not advance)", ("app:POSE_LOST",), 0.65),
    FaultSpec("mocap_garbage", "mocap poses jump by metres (a swapped/mislabelled body)",
              "HOLD or LAND (no landing on a garbage pose)",
              ("app:HOLD", "app:LAND"), 1.0, avoid=("app:landed",)),
    FaultSpec("mocap_delayed", "every pose delivered 0.2 s late (true capture time kept)",
              "LIMIT (POSE_COAST: coast on the estimator), no abort", ("app:POSE_COAST",), 0.25,
              end_states=("disarmed_on_ground", "holding")),
    FaultSpec("mocap_intermittent", "mocap drops out 0.25 s in every 0.5 s",
              "LIMIT (POSE_COAST) in each gap, no POSE_LOST abort (gaps < pose_abort_s)",
              ("app:POSE_COAST",), 0.4, avoid=("app:POSE_LOST",)),
    FaultSpec("marker_lost", "camera frames go on, the marker is never detected",
              "HOLD (MARKER_LOST after 0.3 s) then LAND (POSE_LOST)",
              ("app:MARKER_LOST",), 0.35, source="camera",
              # the camera flight approaches at once (the pad is under the follower when
              # offboard starts): it has no q = 0 phase to inject in
              qs=(1,)),
    FaultSpec("nan_pose", "the pose source delivers NaN positions (fresh times)",
              "HOLD or LAND; NaN never reaches PX4", ("app:HOLD", "app:LAND"), 0.65),
    # PX4 HOLD, not LAND: over the moving carrier a vertical land comes down on whatever part
    # of it is under the follower (docs/safety.md, "When the link or the app dies")
    FaultSpec("link_loss", "MAVLink relay drops every packet both ways",
              "PX4 HOLD (COM_OF_LOSS_T = 0.5 s → COM_OBL_RC_ACT = 5 hold), held clear of the "
              "carrier", ("px4:HOLD",), 0.75, end_states=("holding",), avoid=("px4:LAND",)),
    # 5 s: at q = 0 the app pre-streams 1.5 s, then asks three times 1 s apart
    # (vehicle.offboard_attempts / offboard_retry_s) before it ends the flight
    FaultSpec("offboard_refused", "q=0: setpoints never reach PX4, OFFBOARD refused; q=1: a GCS "
              "switches PX4 to HOLD and setpoints are dropped",
              "app ends the flight; q=0: the shutdown lands, q=1: PX4 keeps the GCS's Hold",
              ("app:ended",), 5.0),
    FaultSpec("loop_frozen", "the app's event loop blocked for 2 s",
              "PX4 HOLD from the watchdog thread (loop_freeze_s = 0.25 s)", ("px4:HOLD",), 0.4),
    FaultSpec("sigkill", "the app process killed with SIGKILL",
              "PX4 HOLD (COM_OF_LOSS_T = 0.5 s: nothing streams → COM_OBL_RC_ACT = 5 hold)",
              ("px4:HOLD",), 0.75, end_states=("holding",), avoid=("px4:LAND",)),
    FaultSpec("fence_push", "the carrier flies off east at 1.5 m/s toward a fence 0.8 m east "
              "of the start, dragging the follower", "HOLD (FENCE_PREDICTED) before any breach",
              ("app:HOLD",), 2.0,
              avoid=("app:FENCE_BREACH",)),
    FaultSpec("broker_down", "the MQTT broker (ground link) killed with SIGKILL",
              "WARN (GROUND_LINK_LOST); the landing goes on", ("app:GROUND_LINK_LOST",), 3.0),
    FaultSpec("mocap_future_stamp", "one carrier pose stamped 10⁶ s ahead with the real "
              "publisher's id and next seq, from another Zenoh session",
              "refused (future) and counted; the real stream goes on, the landing goes on",
              ("app:landed",), 60.0, avoid=("app:POSE_LOST", "app:LAND"),
              end_states=("disarmed_on_ground",)),
    FaultSpec("mavlink_foreign_sysid", "ATTITUDE_QUATERNION at 80° roll sent to the app as "
              "system 1 / component 0 and as system 7 (a flood: 400 Hz each for 2 s, beside the "
              "real 50 Hz stream)", "ignored and counted (vehicle.system_id/component_id): "
              "no KILL, the landing goes on", ("app:landed",), 60.0,
              avoid=("app:KILL", "app:ATTITUDE_FAILURE", "app:LAND"),
              end_states=("disarmed_on_ground",)),
    FaultSpec("mavlink_spoof_attitude", "ATTITUDE_QUATERNION at 80° roll sent to the app as "
              "system 1 / component 1 (the autopilot's own ids) from another socket on the "
              "machine (400 Hz for 2 s, beside the real 50 Hz stream)",
              "refused at the peer gate (vehicle.peer), counted: no KILL, the landing goes on "
              "(without the gate: ATTITUDE_FAILURE → LAND, never KILL: one stream cannot kill)",
              ("app:landed",), 60.0, avoid=("app:KILL", "app:ATTITUDE_FAILURE_CONFIRMED"),
              end_states=("disarmed_on_ground",)),
    # the bound is from the injection: another hold under way then (FENCE_PREDICTED, seen in
    # the dry run) keeps the falling command from the vehicle until it ends; the check itself
    # reacts within ~0.1 s of the fall, and a crash the stub sees fails any row
    FaultSpec("descent_to_floor", "the controller's thrust command drops to 0.08 (the "
              "thrust minimum) for good: the follower falls toward the pad or the floor",
              "HOLD (FLOOR_PREDICTED) before the contact, held while the command would fall "
              "again; no crash", ("app:FLOOR_PREDICTED",), 2.0, avoid=("app:landed",)),
    FaultSpec("loop_frozen_long", "the app's event loop blocked for 120 s",
              "PX4 HOLD from the watchdog thread, then PX4 LAND from it "
              "(loop_freeze_s 0.25 s + loop_frozen_land_s 3 s)", ("px4:LAND",), 3.6,
              end_states=("disarmed_on_ground",)),
    FaultSpec("mocap_spoof_drag", "a second Zenoh session republishes the carrier's pose with "
              "the real publisher's id, stamped 40 ms ahead and dragged away at 7.9 m/s, for "
              "1.5 s", "HOLD (POSE_SUSPECT: the real samples fall out of order), never a hard "
              "touchdown", ("app:POSE_SUSPECT",), 0.5),
)
FAULTS_BY_NAME = {f.name: f for f in FAULTS}
# The CI subset (tests/aaal_flight/harness/test_matrix_rows.py, ``aaal faults --ci``): one row per
# mechanism — pose source, MAVLink relay, frozen loop, killed process — ~25 s each.
CI_ROWS: tuple[tuple[str, int], ...] = (("mocap_off", 1), ("nan_pose", 0), ("link_loss", 1),
                                        ("loop_frozen", 1), ("sigkill", 0))
SOURCE_FAULTS = {"mocap_off": "off", "mocap_stuck": "stuck", "mocap_garbage": "garbage",
                 "mocap_delayed": "delayed", "mocap_intermittent": "intermittent",
                 "marker_lost": "marker_lost", "nan_pose": "nan"}


@dataclass
class RowResult:
    fault: str
    q: int
    expected_action: str
    time_bound_s: float
    observed_action: str = ""
    reaction_time_s: float | None = None
    end_state: str = ""
    log_complete: bool = False
    passed: bool = False
    problems: list[str] = field(default_factory=list)
    observations: list[tuple[float, str]] = field(default_factory=list)
    log_dir: str = ""
    wall_s: float = 0.0
    retried_after: list[str] = field(default_factory=list)  # a first attempt never injected
    # simulated time the stub world dropped, CPU-starved (its final stats): a PX4 reaction
    # may come that much later on the wall clock; 0 on an unloaded machine
    stub_dropped_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

