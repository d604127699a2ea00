"""The detector's parameters (pixels of the input image), one frozen dataclass for both the
marker search (:mod:`aaal_flight.vision.marker_search`) and the pose solving
(:mod:`aaal_flight.vision.pad_pose`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from mocap.base.tomlconf import bounds, positive


@dataclass(frozen=True)
class DetectorConfig:
    """Detection and pose parameters (pixels of the input image)."""

    corner_refine: Literal["subpix", "contour", "none"] = "subpix"
    # Adaptive-threshold windows: each window is one more thresholding and contour pass. One
    # 9 px window found every marker from 0.1 m to 3 m in bench/vision.py (clean and blurred)
    # at ~2/3 of the CPU time of two windows (5 and 25 px).
    adaptive_thresh_win_min_px: int = field(default=9, metadata=bounds(3, 99))
    adaptive_thresh_win_max_px: int = field(default=9, metadata=bounds(3, 199))
    adaptive_thresh_win_step_px: int = field(default=20, metadata=bounds(1, 199))
    min_marker_perimeter_rate: float = field(default=0.05, metadata=bounds(0.001, 4.0))
    # ArUco 3 (Romero-Ramirez et al. 2018): thresholds a downscaled image and refines the
    # corners at full resolution.
    use_aruco3: bool = False
    # Second IPPE solution this many times worse (RMS reprojection) → the first is taken
    # outright. With 0.3 px corner noise a 27 px marker shows wrong solutions up to ratio ~10,
    # so the ratio alone decides only when it is large (close range, big markers).
    flip_ratio_min: float = field(default=20.0, metadata=bounds(1.0, 1e9))
    # Three or more markers: both solutions are refined and this ratio of their RMS errors
    # decides (over 12+ corners the RMS is a sound statistic: ~7 % spread, less in a ratio).
    flip_ratio_min_fused: float = field(default=1.2, metadata=bounds(1.0, 1e9))
    # A solution whose pad normal is tilted more than this from world up is not the carrier.
    max_pad_tilt_deg: float = field(default=35.0, metadata=bounds(0.0, 90.0))
    # The previous pose counts for continuity only this long.
    continuity_max_age_s: float = field(default=0.5, metadata=positive())
    max_reprojection_error_px: float = field(default=2.0, metadata=positive())
    refine_lm: bool = True
    # Markers at least this wide (px; 0: never) get their corners from their four edges
    # (aaal_flight/vision/edges.py), which motion blur does not shift; sub-pixel corners
    # move into a blurred marker by about half the blur (2.7 px under the 11 px blur of a
    # table-2 touchdown). Costs ~0.25 ms for one marker, ~0.3 ms for four.
    edge_refine_min_px: float = field(default=120.0, metadata=bounds(0.0, 10000.0))
    edge_refine_max_shift_px: float = field(default=8.0, metadata=positive())
    edge_refine_max_markers: int = field(default=4, metadata=bounds(1, 1000))  # the biggest
    # A fit refused or worse than this RMS (px) is tried again with the edges of markers
    # down to ``edge_refine_retry_min_px`` (0: never): a blurred frame costs ~0.3 ms more,
    # a sharp one nothing (table-2 start: 12 px of blur on three 105 px markers, 5.9 px RMS
    # from sub-pixel corners, 0.5 px from edges).
    edge_refine_retry_error_px: float = field(default=0.7, metadata=positive())
    edge_refine_retry_min_px: float = field(default=30.0, metadata=bounds(0.0, 10000.0))
    # Without a region of interest the frame is first searched shrunk by this factor (1: off)
    # and the corners refined at full size; taken when it yields two markers or one at least
    # ``coarse_single_min_px`` wide (one small marker is a poor pose: the landing point is a
    # lever arm away), else the full frame is searched.
    coarse_scale: float = field(default=0.5, metadata=bounds(0.1, 1.0))
    coarse_single_min_px: float = field(default=60.0, metadata=positive())
    # markers found shrunk but narrower than this (full-size px) are dropped (a 33 px marker
    # found at half size and refined at full size was ~2x less accurate than at full size)
    coarse_min_marker_px: float = field(default=40.0, metadata=positive())
    # With a previous pose but markers too big for regions of interest, the shrink goes as
    # far as leaves the smallest predicted marker this wide (down to a quarter).
    coarse_target_px: float = field(default=40.0, metadata=positive())
    # PnP over at most this many markers (0: all seen): the biggest first, then those nearest
    # the landing point. Beyond ~12 markers the pose gains little and PnP + LM grow with the
    # point count (0.6 ms for 49 markers, 196 points).
    max_markers_fused: int = field(default=12, metadata=bounds(0, 1000))
    # Region of interest: with a previous pose (within continuity_max_age_s) the markers
    # are predicted in the image (rotated by the follower's attitude change), the
    # first ``roi_max_markers`` whole ones of at least ``roi_min_marker_px`` in the fusion's
    # order are searched, each in its box grown by ``roi_margin_px`` plus what
    # ``roi_margin_m`` on the pad spans at its depth (0.025 m: 0.75 m/s of unpredicted
    # relative motion at 30 Hz, the rotation being predicted), while the boxes fit in
    # ``roi_max_area_frac`` of the frame; the
    # whole frame is searched when there is no recent pose, fewer than ``roi_min_markers``
    # (or all the candidates) fit, fewer than half of them are found or the fit fails.
    roi_tracking: bool = True
    roi_max_markers: int = field(default=8, metadata=bounds(1, 1000))
    roi_min_markers: int = field(default=2, metadata=bounds(1, 1000))
    roi_min_marker_px: float = field(default=18.0, metadata=bounds(4.0, 10000.0))
    roi_margin_px: float = field(default=16.0, metadata=bounds(0.0, 10000.0))
    roi_margin_m: float = field(default=0.025, metadata=bounds(0.0, 10.0))
    # A fit in the regions worse than this RMS (px), and than 1.5 x the last fit's + 0.3 px,
    # is checked against the whole frame.
    roi_max_rms_px: float = field(default=0.9, metadata=positive())
    # A region covering more than this share of the frame saves nothing: search the frame.
    roi_max_area_frac: float = field(default=0.4, metadata=bounds(0.0, 1.0))
