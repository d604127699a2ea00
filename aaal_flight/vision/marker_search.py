"""Where the pad's markers are in a frame: ArUco search of the whole frame, of a shrunk
frame, or of regions of interest predicted from the previous pose, and corner refinement.

The search yields :class:`MarkerObservation` (corners in image pixels); fusing them into a
pad pose is :mod:`aaal_flight.vision.pad_pose`. Pure apart from OpenCV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from aaal_flight.vision.detector_config import DetectorConfig
from aaal_flight.vision.edges import refine_corners_by_edges
from mocap.base.frames import quat_normalize, quat_to_rotmat
from mocap.scene.pad import CameraModel, PadLayout, dictionary_bits

if TYPE_CHECKING:
    from aaal_flight.vision.pad_pose import PadDetection

_REFINE = {"subpix": cv2.aruco.CORNER_REFINE_SUBPIX, "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
           "none": cv2.aruco.CORNER_REFINE_NONE}


@dataclass(frozen=True)
class MarkerObservation:
    """Refined corners (4, 2) of one pad marker, ArUco order (TL, TR, BR, BL), pixels."""

    marker_id: int
    corners_px: np.ndarray


# ArUco's defaults for its sub-pixel refinement (30 iterations, 0.1 px)
_SUBPIX_CRIT = (cv2.TERM_CRITERIA_MAX_ITER | cv2.TERM_CRITERIA_EPS, 30, 0.1)


def side_px(corners_px: np.ndarray) -> float:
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


class MarkerSearch:
    """Finds the pad's markers (ids of other markers are ignored) and, given the previous
    pose, predicts where to look first."""

    def __init__(self, camera: CameraModel, layout: PadLayout, config: DetectorConfig) -> None:
        self.camera, self.layout, self.config = camera, layout, config
        c = config
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = _REFINE[c.corner_refine]
        params.adaptiveThreshWinSizeMin = c.adaptive_thresh_win_min_px
        params.adaptiveThreshWinSizeMax = c.adaptive_thresh_win_max_px
        params.adaptiveThreshWinSizeStep = c.adaptive_thresh_win_step_px
        params.minMarkerPerimeterRate = c.min_marker_perimeter_rate
        params.useAruco3Detection = c.use_aruco3
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, layout.dictionary))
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
        self._corners = {m.id: m.corners_pad_m() for m in layout.markers}
        ids = [m.id for m in layout.markers]
        self._all_corners = np.concatenate([self._corners[i] for i in ids])  # (4M, 3)
        # regions of interest: nearest the landing point in units of the marker's size
        self._roi_key = (np.array([math.hypot(m.x_m, m.y_m) for m in layout.markers])
                         / np.array([m.size_m for m in layout.markers]))
        self._cells = dictionary_bits(layout.dictionary) + 2  # bits + black border
        self.predicted_side_px: float | None = None  # smallest whole marker predicted
        coarse = cv2.aruco.DetectorParameters()
        for name in ("adaptiveThreshWinSizeMin", "adaptiveThreshWinSizeMax",
                     "adaptiveThreshWinSizeStep", "minMarkerPerimeterRate"):
            setattr(coarse, name, getattr(params, name))
        coarse.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE  # done at full size
        self._coarse_detector = cv2.aruco.ArucoDetector(dictionary, coarse)

    def observe(self, image: np.ndarray, rois: list[tuple[Box, float]] | None = None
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
        sides = [side_px(p) for p in pts]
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
        sides = [side_px(o.corners_px) for o in obs]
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

    def predict_markers(self, last: PadDetection | None, last_q_wxyz: np.ndarray | None,
                        t_image_s: float, q_follower_wxyz: np.ndarray | None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Where the previous pose ``last`` (seen at follower attitude ``last_q_wxyz``, body
        FLU → world ENU) puts every marker (layout order) in this image: corners
        (M, 4, 2) px, centre depths (M,) m and whether all four corners are in front;
        ``None`` without a pose within ``continuity_max_age_s``.

        The follower's body origin is assumed not to have moved but to have turned as its
        attitude did (given ``q_follower_wxyz`` now and at the previous pose; the camera,
        off the origin, moves with the turn): at 30 Hz the rotation is most of the image
        motion."""
        if last is None or not \
                0.0 <= t_image_s - last.t_image_s <= self.config.continuity_max_age_s:
            return None
        r_cp, t_cp = last.r_cam_pad, last.p_pad_cam_m
        if q_follower_wxyz is not None and last_q_wxyz is not None:
            r_bc = self.camera.r_body_cam
            r_wb_prev = quat_to_rotmat(last_q_wxyz)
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

    def predict_rois(self, last: PadDetection | None, last_q_wxyz: np.ndarray | None,
                     width_px: int, height_px: int, t_image_s: float,
                     q_follower_wxyz: np.ndarray | None
                     ) -> tuple[list[tuple[Box, float]], int] | None:
        """Boxes ``(x0, y0, x1, y1)`` to search first, each with the smallest marker side
        (px) to look for in it, and how many markers should be found; ``None``: search the
        whole frame.

        From :meth:`predict_markers` (the margin covers the unpredicted motion). Markers are
        taken nearest the landing point first (in units of their size), one box each grown
        by the margin, overlapping boxes merged when that costs no area, while the boxes'
        total area stays within ``roi_max_area_frac`` of the frame: a few grid markers close
        in, the big markers far off."""
        c = self.config
        self.predicted_side_px = None
        pred = (self.predict_markers(last, last_q_wxyz, t_image_s, q_follower_wxyz)
                if c.roi_tracking else None)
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
        self.predicted_side_px = float(side[cand].min())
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
