"""ArUco landing-pad detection and pose: one module for real and rendered frames.

Pipeline per frame: ``cv2.aruco.ArucoDetector`` with sub-pixel corner refinement → keep the
markers that are on the pad → one PnP over *all* corners of the seen markers with the pad
geometry (``mocap/scene/pad.py``), so whichever markers are in view fuse into one pad pose →
two-solution flip rejection → Levenberg–Marquardt refinement → pose in the camera frame and,
through the camera→body extrinsics, in the follower body frame, stamped with the image time.

The flip: a planar target seen small or nearly face-on has two PnP poses with almost the same
reprojection error, mirrored about the line of sight (IPPE returns both). In order: the
gravity limit (given the follower attitude at the image time, a solution whose pad normal is
tilted beyond ``max_pad_tilt_deg`` from world up is refused: a physical bound, so it comes
first), the error ratio (the better one is taken when the other reprojects
``flip_ratio_min`` times worse), continuity with the previous accepted pose (the smaller
sum of the normal's change and, given the attitude, its tilt from level), the more nearly
level solution, and finally the lower error (flagged ``ambiguous``). Measured on a 27 px
marker with 0.3 px corner noise, a wrong solution can win by a ratio of ~30, which is why the
ratio is not trusted first.

A single marker uses ``SOLVEPNP_IPPE_SQUARE`` in its own frame; several use ``SOLVEPNP_IPPE``
on the coplanar corners. Pure apart from OpenCV: the image time is an argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from aaal_flight.vision.edges import refine_corners_by_edges
from mocap.base.frames import quat_normalize, quat_to_rotmat, rotmat_to_quat
from mocap.base.tomlconf import bounds, positive
from mocap.scene.pad import CameraModel, PadLayout, dictionary_bits

FlipChoice = Literal["single", "ratio", "continuity", "gravity", "ambiguous"]

_REFINE = {"subpix": cv2.aruco.CORNER_REFINE_SUBPIX, "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
           "none": cv2.aruco.CORNER_REFINE_NONE}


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


@dataclass(frozen=True)
class PadDetection:
    """The pad pose seen in one image, taken at ``t_image_s``.

    ``r_cam_pad``/``p_pad_cam_m``: pad frame → OpenCV camera frame (rotation, pad origin =
    landing point). ``r_body_pad``/``p_pad_body_m``: the same in the follower body FLU frame.
    ``ambiguity_ratio``: RMS reprojection error of the rejected flip over the chosen one.
    """

    t_image_s: float
    marker_ids: tuple[int, ...]
    r_cam_pad: np.ndarray
    p_pad_cam_m: np.ndarray
    r_body_pad: np.ndarray
    p_pad_body_m: np.ndarray
    reprojection_error_px: float
    ambiguity_ratio: float
    flip_choice: FlipChoice

    @property
    def q_body_pad_wxyz(self) -> np.ndarray:
        """Pad → body FLU attitude, scalar-first."""
        return rotmat_to_quat(self.r_body_pad)

    @property
    def distance_m(self) -> float:
        return float(np.linalg.norm(self.p_pad_cam_m))


@dataclass(frozen=True)
class MarkerObservation:
    """Refined corners (4, 2) of one pad marker, ArUco order (TL, TR, BR, BL), pixels."""

    marker_id: int
    corners_px: np.ndarray


# ArUco's defaults for its sub-pixel refinement (30 iterations, 0.1 px)
_SUBPIX_CRIT = (cv2.TERM_CRITERIA_MAX_ITER | cv2.TERM_CRITERIA_EPS, 30, 0.1)


def _side_px(corners_px: np.ndarray) -> float:
    """Shortest side of a marker's image quadrilateral (4, 2), pixels."""
    d = corners_px - corners_px[[3, 0, 1, 2]]
    return float(np.sqrt((d * d).sum(axis=1).min()))


Box = tuple[int, int, int, int]


def _merge_boxes(boxes: list[tuple[Box, float]]) -> list[tuple[Box, float]]:
    """Boxes ``(x0, y0, x1, y1)`` (with the smallest marker side sought in each) merged
    pairwise while their union is no larger than the two apart: neighbouring small
    markers become one search, distant big ones stay apart."""
    out = list(boxes)
    i = 0
    while i < len(out):
        for j in range(i + 1, len(out)):
            (a, sa), (b, sb) = out[i], out[j]
            u = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
            if (u[2] - u[0]) * (u[3] - u[1]) <= (a[2] - a[0]) * (a[3] - a[1]) + \
                    (b[2] - b[0]) * (b[3] - b[1]):
                out[i] = (u, min(sa, sb))
                del out[j]
                i = -1  # the grown box may now swallow earlier ones: start over
                break
        i += 1
    return out


def _rms(obj: np.ndarray, img: np.ndarray, rvec: np.ndarray, tvec: np.ndarray,
         camera: CameraModel) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.camera_matrix, camera.dist_coeffs)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


class PadDetector:
    """Detects the pad in grey (or BGR) frames and returns its pose; keeps the previous pose
    for the flip continuity check (call :meth:`reset` after a gap or on a new flight)."""

    def __init__(self, camera: CameraModel | None = None, layout: PadLayout | None = None,
                 config: DetectorConfig | None = None) -> None:
        self.camera = camera or CameraModel()
        self.layout = layout or PadLayout()
        self.config = config or DetectorConfig()
        c = self.config
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = _REFINE[c.corner_refine]
        params.adaptiveThreshWinSizeMin = c.adaptive_thresh_win_min_px
        params.adaptiveThreshWinSizeMax = c.adaptive_thresh_win_max_px
        params.adaptiveThreshWinSizeStep = c.adaptive_thresh_win_step_px
        params.minMarkerPerimeterRate = c.min_marker_perimeter_rate
        params.useAruco3Detection = c.use_aruco3
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.layout.dictionary))
        self._params = params
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        # a second detector for regions of interest, whose minimum perimeter follows the
        # predicted marker size (ArUco's rate is relative to the searched image's size)
        self._roi_params = cv2.aruco.DetectorParameters()
        for name in ("cornerRefinementMethod", "adaptiveThreshWinSizeMin",
                     "adaptiveThreshWinSizeMax", "adaptiveThreshWinSizeStep",
                     "useAruco3Detection"):
            setattr(self._roi_params, name, getattr(params, name))
        self._roi_detector = cv2.aruco.ArucoDetector(dictionary, self._roi_params)
        self._corners = {m.id: m.corners_pad_m() for m in self.layout.markers}
        self._sizes = {m.id: m.size_m for m in self.layout.markers}
        self._ids = np.array([m.id for m in self.layout.markers])
        self._all_corners = np.concatenate([self._corners[i] for i in self._ids])  # (4M, 3)
        self._centre_dist = np.array([math.hypot(m.x_m, m.y_m) for m in self.layout.markers])
        self._rank = {m.id: (-m.size_m, float(d)) for m, d in
                      zip(self.layout.markers, self._centre_dist, strict=True)}
        # regions of interest: nearest the landing point in units of the marker's size
        self._roi_key = self._centre_dist / np.array([m.size_m for m in self.layout.markers])
        self._cells = dictionary_bits(self.layout.dictionary) + 2  # bits + black border
        self._last: PadDetection | None = None
        self._last_q: np.ndarray | None = None
        self._blurred = False  # the last fit needed the edges of the smaller markers too
        self.roi_searches = 0  # frames searched in a region of interest first ...
        self.roi_fallbacks = 0  # ... of which the whole frame had to be searched after all
        self._predicted_side_px: float | None = None  # smallest whole marker predicted
        self.coarse_fallbacks = 0  # frames the shrunk image did not do and were searched whole
        coarse = cv2.aruco.DetectorParameters()
        for name in ("adaptiveThreshWinSizeMin", "adaptiveThreshWinSizeMax",
                     "adaptiveThreshWinSizeStep", "minMarkerPerimeterRate"):
            setattr(coarse, name, getattr(params, name))
        coarse.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE  # done at full size
        self._coarse_detector = cv2.aruco.ArucoDetector(dictionary, coarse)

    def reset(self) -> None:
        self._last = None
        self._last_q = None
        self._blurred = False

    def observe(self, image: np.ndarray,
                rois: list[tuple[tuple[int, int, int, int], float]] | None = None
                ) -> list[MarkerObservation]:
        """Pad markers found in ``image`` (markers of other ids are ignored). ``rois``:
        search only boxes ``(x0, y0, x1, y1)``, each for markers of at least the given side
        (px); corners stay in image pixels."""
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if rois is None:
            corners, ids, _ = self._detector.detectMarkers(gray)
            return self._pad_markers(corners, ids, np.zeros(2))
        out: dict[int, MarkerObservation] = {}
        bad: set[int] = set()
        for (x0, y0, x1, y1), min_side_px in rois:
            # ArUco's minimum perimeter is relative to the larger side of the searched image
            self._roi_params.minMarkerPerimeterRate = min(
                0.6 * 4.0 * min_side_px / max(x1 - x0, y1 - y0), 4.0)
            self._roi_detector.setDetectorParameters(self._roi_params)
            corners, ids, _ = self._roi_detector.detectMarkers(
                np.ascontiguousarray(gray[y0:y1, x0:x1]))
            for o in self._pad_markers(corners, ids, np.array([x0, y0], dtype=float)):
                prev = out.get(o.marker_id)
                # boxes overlap: the same marker found twice is one marker, two places are not
                if prev is not None and np.abs(prev.corners_px - o.corners_px).max() > 2.0:
                    bad.add(o.marker_id)
                out.setdefault(o.marker_id, o)
        return [o for i, o in out.items() if i not in bad]

    def _pad_markers(self, corners: tuple[np.ndarray, ...], ids: np.ndarray | None,
                     offset_px: np.ndarray) -> list[MarkerObservation]:
        if ids is None:
            return []
        flat = [int(i) for i in ids.ravel()]
        # A marker id seen twice is a reflection or a second pad: trust neither copy.
        return [MarkerObservation(i, c.reshape(4, 2).astype(float) + offset_px)
                for c, i in zip(corners, flat, strict=True)
                if i in self._corners and flat.count(i) == 1]

    def detect(self, image: np.ndarray, t_image_s: float,
               q_follower_wxyz: np.ndarray | None = None) -> PadDetection | None:
        """Pad pose in ``image`` taken at ``t_image_s``, or ``None`` if no pad marker is seen
        or the fit is poor. ``q_follower_wxyz`` (body FLU → world ENU at the image time,
        optional) enables the gravity prior of the flip check and the attitude correction
        of the regions of interest."""
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        plan = self.predict_rois(gray.shape[1], gray.shape[0], t_image_s, q_follower_wxyz)
        if plan is not None:
            rois, n_expected = plan
            self.roi_searches += 1
            # (a blurred sequence reprojects worse throughout: judged against its last fit)
            assert self._last is not None
            limit_px = max(self.config.roi_max_rms_px,
                           1.5 * self._last.reprojection_error_px + 0.3)
            obs = self.observe(gray, rois)
            roi_det = None
            if 2 * len(obs) >= n_expected:
                roi_det = self._solve(gray, obs, t_image_s, q_follower_wxyz)
                # a fit clearly worse than a sharp frame's: the boxes may have kept the wrong
                # mix (one big marker and small ones pulled its way): look at everything
                if roi_det is not None and roi_det.reprojection_error_px <= limit_px:
                    return roi_det
            self.roi_fallbacks += 1
            det = self._search_whole(gray, t_image_s, q_follower_wxyz)
            return det if det is not None else roi_det
        return self._search_whole(gray, t_image_s, q_follower_wxyz)

    def _search_whole(self, gray: np.ndarray, t_image_s: float,
                      q_follower_wxyz: np.ndarray | None) -> PadDetection | None:
        """The frame without regions of interest: shrunk first, then at full size."""
        c = self.config
        scale = c.coarse_scale
        if self._predicted_side_px is not None:
            # tracking close in (markers too big for a region of interest): shrink as far as
            # keeps the smallest predicted marker ``coarse_target_px`` wide
            scale = min(scale, max(c.coarse_target_px / self._predicted_side_px, 0.25))
        if scale < 1.0:
            obs = self.observe_coarse(gray, scale)
            if len(obs) >= 2 or (obs and _side_px(obs[0].corners_px) >=
                                 c.coarse_single_min_px):
                det = self._solve(gray, obs, t_image_s, q_follower_wxyz)
                if det is not None:
                    return det
            self.coarse_fallbacks += 1
        return self._solve(gray, self.observe(gray), t_image_s, q_follower_wxyz)

    def _solve(self, gray: np.ndarray, obs: list[MarkerObservation], t_image_s: float,
               q_follower_wxyz: np.ndarray | None) -> PadDetection | None:
        """:meth:`fuse` of the selected markers, big ones fitted by their edges; when the fit
        is refused or reprojects worse than ``edge_refine_retry_error_px`` (a motion-blurred
        frame: the sub-pixel corners of a blurred marker are pulled inwards), once more with
        the edges of the markers down to ``edge_refine_retry_min_px``, the better fit kept."""
        c = self.config
        obs = self.select(obs)
        if not obs:
            return None
        # After a frame that needed the retry the next is likely blurred too (blur comes
        # from the motion, which lasts): go straight to the wider edge fit, once.
        lo = c.edge_refine_retry_min_px if self._blurred else None
        det = self.pose_from_observations(self.refine(gray, obs, lo), t_image_s,
                                          q_follower_wxyz)
        blurred = self._blurred and det is not None
        if not self._blurred and c.edge_refine_retry_min_px > 0.0 and (
                det is None or det.reprojection_error_px > c.edge_refine_retry_error_px) and \
                self._n_edge(obs, c.edge_refine_retry_min_px) > \
                self._n_edge(obs, c.edge_refine_min_px):
            ref = self.refine(gray, obs, c.edge_refine_retry_min_px)
            if any(a is not b for a, b in zip(ref, obs, strict=True)):
                again = self.pose_from_observations(ref, t_image_s, q_follower_wxyz)
                if again is not None and (det is None or again.reprojection_error_px <
                                          det.reprojection_error_px):
                    det, blurred = again, True
        self._blurred = blurred
        if det is not None:
            self._remember(det, q_follower_wxyz)
        return det

    def _n_edge(self, obs: list[MarkerObservation], min_side_px: float) -> int:
        """How many markers :meth:`refine` fits by their edges at ``min_side_px``."""
        if min_side_px <= 0.0:
            return 0
        n = sum(_side_px(o.corners_px) >= min_side_px for o in obs)
        return min(n, self.config.edge_refine_max_markers)

    def _remember(self, det: PadDetection, q_follower_wxyz: np.ndarray | None) -> None:
        self._last = det
        self._last_q = None if q_follower_wxyz is None else \
            quat_normalize(np.asarray(q_follower_wxyz, float))

    def observe_coarse(self, gray: np.ndarray, scale: float) -> list[MarkerObservation]:
        """Pad markers found in ``gray`` shrunk by ``scale`` (a quarter of the pixels at
        0.5), corners refined in the full image (``cv2.cornerSubPix``, window 0.3 of a cell,
        2 to 5 px, as ArUco's own refinement)."""
        s = scale
        h, w = gray.shape
        small = cv2.resize(gray, (max(int(round(w * s)), 8), max(int(round(h * s)), 8)),
                           interpolation=cv2.INTER_AREA)
        corners, ids, _ = self._coarse_detector.detectMarkers(small)
        sx, sy = w / small.shape[1], h / small.shape[0]
        obs = self._pad_markers(corners, ids, np.zeros(2))
        if not obs:
            return obs
        pts = np.array([o.corners_px for o in obs])  # (M, 4, 2), shrunk-image pixels
        # pixel centres: x_full + 0.5 = (x_small + 0.5) * scale
        pts[..., 0] = (pts[..., 0] + 0.5) * sx - 0.5
        pts[..., 1] = (pts[..., 1] + 0.5) * sy - 0.5
        sides = [_side_px(p) for p in pts]
        # small ones found shrunk have corners too rough for the refinement's window
        keep = [k for k, v in enumerate(sides) if v >= self.config.coarse_min_marker_px]
        obs, pts, sides = [obs[k] for k in keep], pts[keep], [sides[k] for k in keep]
        if not obs:
            return obs
        wins = [int(np.clip(round(0.3 * v / self._cells), 2, 5)) for v in sides]
        # markers that refine() will fit by their edges only need their sides roughly
        c = self.config
        edge = set(np.argsort(sides)[::-1][:c.edge_refine_max_markers].tolist()) \
            if c.edge_refine_min_px > 0.0 else set()
        wins = [0 if k in edge and sides[k] >= c.edge_refine_min_px else w
                for k, w in enumerate(wins)]
        out = pts.astype(np.float32)
        for win in set(wins) - {0}:
            sel = [k for k, v in enumerate(wins) if v == win]
            p = pts[sel].reshape(-1, 1, 2).astype(np.float32)
            cv2.cornerSubPix(gray, p, (win, win), (-1, -1), _SUBPIX_CRIT)
            out[sel] = p.reshape(-1, 4, 2)
        return [MarkerObservation(o.marker_id, c.astype(float))
                for o, c in zip(obs, out, strict=True)]

    def refine(self, gray: np.ndarray, obs: list[MarkerObservation],
               min_side_px: float | None = None) -> list[MarkerObservation]:
        """Corners of the (up to ``edge_refine_max_markers`` biggest) markers at least
        ``min_side_px`` (default ``edge_refine_min_px``) wide re-estimated from their edges
        (:mod:`aaal_flight.vision.edges`: unbiased under motion blur); the others and those
        whose edges fail are returned as they were (the same objects)."""
        c = self.config
        lo = c.edge_refine_min_px if min_side_px is None else min_side_px
        if lo <= 0.0 or not obs:
            return obs
        sides = [_side_px(o.corners_px) for o in obs]
        big = [k for k in np.argsort(sides)[::-1][:c.edge_refine_max_markers]
               if sides[k] >= lo]
        if not big:
            return obs
        ref = refine_corners_by_edges(gray, np.array([obs[k].corners_px for k in big]),
                                      c.edge_refine_max_shift_px, self._cells)
        if ref is None:
            return obs
        out = list(obs)
        for k, corners in zip(big, ref, strict=True):
            if not np.array_equal(corners, obs[k].corners_px):
                out[k] = MarkerObservation(obs[k].marker_id, corners)
        return out

    def predict_markers(self, t_image_s: float, q_follower_wxyz: np.ndarray | None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Where the previous pose puts every marker (layout order) in this image: corners
        (M, 4, 2) px, centre depths (M,) m and whether all four corners are in front;
        ``None`` without a pose within ``continuity_max_age_s``.

        The follower's body origin is assumed not to have moved but to have turned as its
        attitude did (given ``q_follower_wxyz`` now and at the previous pose; the camera,
        off the origin, moves with the turn): at 30 Hz the rotation is most of the image
        motion."""
        last = self._last
        if last is None or not \
                0.0 <= t_image_s - last.t_image_s <= self.config.continuity_max_age_s:
            return None
        r_cp, t_cp = last.r_cam_pad, last.p_pad_cam_m
        if q_follower_wxyz is not None and self._last_q is not None:
            r_bc = self.camera.r_body_cam
            r_wb_prev = quat_to_rotmat(self._last_q)
            r_wb_now = quat_to_rotmat(quat_normalize(np.asarray(q_follower_wxyz, float)))
            r_wc_now = r_wb_now @ r_bc
            turn = r_wc_now.T @ (r_wb_prev @ r_bc)
            # the body turns about its origin, so the camera, t_body_cam off it, moves too
            moved = (r_wb_now - r_wb_prev) @ self.camera.t_body_cam
            r_cp, t_cp = turn @ r_cp, turn @ t_cp - r_wc_now.T @ moved
        pts_c = self._all_corners @ r_cp.T + t_cp
        # markers reaching behind the camera (a far part of the pad, seen tilted from close
        # in) are not in view; their projection would be mirrored
        front = np.all(pts_c[:, 2].reshape(-1, 4) > 1e-2, axis=1)
        if not np.any(front):
            return None
        px, _ = cv2.projectPoints(pts_c, np.zeros(3), np.zeros(3), self.camera.camera_matrix,
                                  self.camera.dist_coeffs)
        return px.reshape(-1, 4, 2), pts_c[:, 2].reshape(-1, 4).mean(axis=1), front

    def predict_rois(self, width_px: int, height_px: int, t_image_s: float,
                     q_follower_wxyz: np.ndarray | None
                     ) -> tuple[list[tuple[tuple[int, int, int, int], float]], int] | None:
        """Boxes ``(x0, y0, x1, y1)`` to search first, each with the smallest marker side
        (px) to look for in it, and how many markers should be found; ``None``: search the
        whole frame.

        From :meth:`predict_markers` (the margin covers the unpredicted motion). Markers are
        taken nearest the landing point first (in units of their size), one box each grown
        by the margin, overlapping boxes merged when that costs no area, while the boxes'
        total area stays within ``roi_max_area_frac`` of the frame: a few grid markers close
        in, the big markers far off."""
        c = self.config
        self._predicted_side_px = None
        pred = self.predict_markers(t_image_s, q_follower_wxyz) if c.roi_tracking else None
        if pred is None:
            return None
        px, depth_m, front = pred
        side = np.linalg.norm(px - np.roll(px, 1, axis=1), axis=2).min(axis=1)
        m = 4.0
        inside = np.all((px[..., 0] >= m) & (px[..., 0] <= width_px - 1 - m) &
                        (px[..., 1] >= m) & (px[..., 1] <= height_px - 1 - m), axis=1)
        cand = np.flatnonzero(front & inside & (side >= c.roi_min_marker_px))
        if cand.size == 0:
            return None
        self._predicted_side_px = float(side[cand].min())
        # nearest the landing point first: small boxes while the grid is big enough,
        # the big markers once it is not (and its error grows with the lever arm)
        cand = cand[np.argsort(self._roi_key[cand], kind="stable")]
        budget = c.roi_max_area_frac * width_px * height_px
        boxes: list[tuple[Box, float]] = []
        n_chosen = 0
        for i in cand[:c.roi_max_markers]:
            # the image moves by (relative motion) x f / depth: a margin in pad metres
            grow = c.roi_margin_px + c.roi_margin_m * self.camera.fx_px / float(depth_m[i])
            box = (max(int(px[i, :, 0].min() - grow), 0), max(int(px[i, :, 1].min() - grow), 0),
                   min(int(math.ceil(px[i, :, 0].max() + grow)) + 1, width_px),
                   min(int(math.ceil(px[i, :, 1].max() + grow)) + 1, height_px))
            trial = _merge_boxes([*boxes, (box, float(side[i]))])
            if sum((b[2] - b[0]) * (b[3] - b[1]) for b, _ in trial) > budget:
                continue
            boxes, n_chosen = trial, n_chosen + 1
        # Fewer markers than that in budget (close range, where markers are big and few):
        # the whole frame is cheap then and the pose needs every marker.
        if n_chosen == 0 or n_chosen < min(c.roi_min_markers, cand.size):
            return None
        return boxes, n_chosen

    def fuse(self, obs: list[MarkerObservation], t_image_s: float,
             q_follower_wxyz: np.ndarray | None = None) -> PadDetection | None:
        """:meth:`pose_from_observations` that also remembers the pose for continuity."""
        if not obs:
            return None
        det = self.pose_from_observations(obs, t_image_s, q_follower_wxyz)
        if det is not None:
            self._remember(det, q_follower_wxyz)
        return det

    def select(self, obs: list[MarkerObservation]) -> list[MarkerObservation]:
        """The markers the PnP uses: all, or the ``max_markers_fused`` biggest (on the pad),
        then nearest the landing point."""
        k = self.config.max_markers_fused
        if k == 0 or len(obs) <= k:
            return obs
        return sorted(obs, key=lambda o: self._rank[o.marker_id])[:k]

    def pose_from_observations(self, obs: list[MarkerObservation], t_image_s: float,
                               q_follower_wxyz: np.ndarray | None = None
                               ) -> PadDetection | None:
        """Fuse the observed markers into one pad pose (see module doc); reads, but does not
        update, the previous pose used for continuity."""
        obs = self.select(obs)
        cam = self.camera
        k, dist = cam.camera_matrix, cam.dist_coeffs
        obj = np.concatenate([self._corners[o.marker_id] for o in obs])
        img = np.concatenate([o.corners_px for o in obs])
        if len(obs) == 1:
            # IPPE_SQUARE wants the marker's own frame; move the result to the pad frame after.
            m = self.layout.marker(obs[0].marker_id)
            h = m.size_m / 2.0
            local = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]])
            n, rvecs, tvecs, errs = cv2.solvePnPGeneric(local, img, k, dist,
                                                        flags=cv2.SOLVEPNP_IPPE_SQUARE)
            c, s = math.cos(m.yaw_rad), math.sin(m.yaw_rad)
            r_pad_marker = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
            t_pad_marker = np.array([m.x_m, m.y_m, 0.0])
            sols = []
            for rv, tv in zip(rvecs[:n], tvecs[:n], strict=True):
                r_cm = cv2.Rodrigues(rv)[0]
                r_cp = r_cm @ r_pad_marker.T
                sols.append((r_cp, tv.ravel() - r_cp @ t_pad_marker))
        else:
            n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, k, dist,
                                                        flags=cv2.SOLVEPNP_IPPE)
            sols = [(cv2.Rodrigues(rv)[0], tv.ravel()) for rv, tv in
                    zip(rvecs[:n], tvecs[:n], strict=True)]
        if n == 0:
            return None
        # solvePnPGeneric's own RMS reprojection errors (the same whichever frame it used)
        errs_px = [float(e) for e in np.ravel(errs)[:n]]
        order = np.argsort(errs_px)
        sols = [sols[i] for i in order]
        errs_px = [errs_px[i] for i in order]
        # The pad faces the camera: its origin is in front and its face normal points back
        # at the camera. A solution breaking either is not a pose at all.
        keep = [i for i, (r, t) in enumerate(sols) if t[2] > 0 and r[:, 2] @ t < 0]
        if not keep:
            return None
        sols = [sols[i] for i in keep]
        errs_px = [errs_px[i] for i in keep]
        fused = len(obs) >= 3 and self.config.refine_lm
        if fused:
            # Several markers: both IPPE solutions refined first, then judged by their
            # refined errors, which over 12+ points are a sound test (IPPE's own errors of a
            # homography fit are not: both ~1 px, the wrong one chosen by continuity and
            # refined into a 1.3 px local minimum 15 mm off, where the right one gave 0.6 px).
            # (no basin guard: both minima are at hand and judged; IPPE's start can be more
            # than 5° off the fused optimum when one big marker joins a cluster of small)
            sols = [self._refine_lm(obj, img, r, t, guard=False) for r, t in sols]
            errs_px = [_rms(obj, img, cv2.Rodrigues(r)[0], t, cam) for r, t in sols]
            order = np.argsort(errs_px)
            sols = [sols[i] for i in order]
            errs_px = [errs_px[i] for i in order]
        idx, choice, ratio = self._choose(sols, errs_px, t_image_s, q_follower_wxyz,
                                          self.config.flip_ratio_min_fused if fused else
                                          self.config.flip_ratio_min)
        r_cp, t_cp = sols[idx]
        if self.config.refine_lm and not fused:
            r_cp, t_cp = self._refine_lm(obj, img, r_cp, t_cp)
        err = errs_px[idx] if fused else _rms(obj, img, cv2.Rodrigues(r_cp)[0], t_cp, cam)
        if not err <= self.config.max_reprojection_error_px:
            return None
        r_bc, t_bc = cam.r_body_cam, cam.t_body_cam
        return PadDetection(
            t_image_s=float(t_image_s), marker_ids=tuple(o.marker_id for o in obs),
            r_cam_pad=r_cp, p_pad_cam_m=t_cp, r_body_pad=r_bc @ r_cp,
            p_pad_body_m=r_bc @ t_cp + t_bc, reprojection_error_px=err,
            ambiguity_ratio=ratio, flip_choice=choice)

    def _refine_lm(self, obj: np.ndarray, img: np.ndarray, r_cp: np.ndarray,
                   t_cp: np.ndarray, guard: bool = True) -> tuple[np.ndarray, np.ndarray]:
        cam = self.camera
        rv, tv = cv2.solvePnPRefineLM(obj, img, cam.camera_matrix, cam.dist_coeffs,
                                      cv2.Rodrigues(r_cp)[0], t_cp.reshape(3, 1).copy())
        r_ref = cv2.Rodrigues(rv)[0]
        # On a flat, small target LM can slide from the chosen solution into the other
        # (flipped) minimum; keep the refinement only when it stays in the chosen basin.
        if not guard or r_ref[:, 2] @ r_cp[:, 2] >= math.cos(math.radians(5.0)):
            return r_ref, tv.ravel()
        return r_cp, t_cp

    def _choose(self, sols: list[tuple[np.ndarray, np.ndarray]], errs_px: list[float],
                t_image_s: float, q_follower_wxyz: np.ndarray | None,
                ratio_min: float) -> tuple[int, FlipChoice, float]:
        if len(sols) == 1:
            return 0, "single", math.inf
        # Half a hundredth of a pixel is the floor of a perfect fit on exact corners.
        ratio = (errs_px[1] + 1e-9) / max(errs_px[0], 1e-9)
        tilts = None
        if q_follower_wxyz is not None:
            r_wc = quat_to_rotmat(quat_normalize(np.asarray(q_follower_wxyz, float))) @ \
                self.camera.r_body_cam
            tilts = [float(np.arccos(np.clip((r_wc @ r[:, 2])[2], -1.0, 1.0))) for r, _ in sols]
            ok = [t <= math.radians(self.config.max_pad_tilt_deg) for t in tilts]
            if ok[0] != ok[1]:  # one of the two would put the carrier past its tilt limit
                i = ok.index(True)
                return i, "gravity", ratio if i == 0 else 1.0 / ratio
        if ratio >= ratio_min:
            return 0, "ratio", ratio
        last = self._last
        recent = last is not None and 0.0 <= t_image_s - last.t_image_s <= \
            self.config.continuity_max_age_s
        if recent:
            assert last is not None
            n_prev = last.r_cam_pad[:, 2]
            # Angle to the previous normal, plus (given the attitude) the tilt from level: a
            # noisy previous pose alone can lead the choice astray, the level prior alone
            # cannot follow a banked carrier; the flip is far off on both.
            score = [float(np.arccos(np.clip(r[:, 2] @ n_prev, -1.0, 1.0))) for r, _ in sols]
            if tilts is not None:
                score = [a + b for a, b in zip(score, tilts, strict=True)]
            i = int(np.argmin(score))
            return i, "continuity", ratio if i == 0 else 1.0 / ratio
        if tilts is not None:
            i = int(np.argmin(tilts))
            return i, "gravity", ratio if i == 0 else 1.0 / ratio
        return 0, "ambiguous", ratio
