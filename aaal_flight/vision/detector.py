"""ArUco landing-pad detection and pose: one module for real and rendered frames.

Pipeline per frame: search for the pad's markers (:mod:`aaal_flight.vision.marker_search`:
regions of interest predicted from the previous pose, else the frame shrunk, else the whole
frame; sub-pixel corners, the biggest markers' corners from their edges) → one PnP over all
their corners with the flip rejected (:mod:`aaal_flight.vision.pad_pose`) → the pose in the
camera and the follower body frames, stamped with the image time. :class:`PadDetector` owns
the order of those steps, their fallbacks and the previous pose; parameters are
:class:`~aaal_flight.vision.detector_config.DetectorConfig`. Pure apart from OpenCV: the
image time is an argument.
"""

from __future__ import annotations

import cv2
import numpy as np

from aaal_flight.vision.detector_config import DetectorConfig
from aaal_flight.vision.marker_search import Box, MarkerObservation, MarkerSearch, side_px
from aaal_flight.vision.pad_pose import PadDetection, PadPoseSolver
from mocap.base.frames import quat_normalize
from mocap.scene.pad import CameraModel, PadLayout

__all__ = ["DetectorConfig", "MarkerObservation", "PadDetection", "PadDetector"]


class PadDetector:
    """Detects the pad in grey (or BGR) frames and returns its pose; keeps the previous pose
    for the flip continuity check (call :meth:`reset` after a gap or on a new flight)."""

    def __init__(self, camera: CameraModel | None = None, layout: PadLayout | None = None,
                 config: DetectorConfig | None = None) -> None:
        self.camera = camera or CameraModel()
        self.layout = layout or PadLayout()
        self.config = config or DetectorConfig()
        self.search = MarkerSearch(self.camera, self.layout, self.config)
        self.solver = PadPoseSolver(self.camera, self.layout, self.config)
        self._corners = self.solver.corners  # pad-frame corners (4, 3) by marker id
        self._last: PadDetection | None = None
        self._last_q: np.ndarray | None = None
        self._blurred = False  # the last fit needed the edges of the smaller markers too
        self.roi_searches = 0  # frames searched in a region of interest first ...
        self.roi_fallbacks = 0  # ... of which the whole frame had to be searched after all
        self.coarse_fallbacks = 0  # frames the shrunk image did not do and were searched whole

    def reset(self) -> None:
        self._last = None
        self._last_q = None
        self._blurred = False

    # ------------------------------------------------------------- the search's steps
    def observe(self, image: np.ndarray, rois: list[tuple[Box, float]] | None = None
                ) -> list[MarkerObservation]:
        """:meth:`MarkerSearch.observe`: the pad markers in ``image`` (or in ``rois``)."""
        return self.search.observe(image, rois)

    def observe_coarse(self, gray: np.ndarray, scale: float) -> list[MarkerObservation]:
        """:meth:`MarkerSearch.observe_coarse`: found shrunk, refined at full size."""
        return self.search.observe_coarse(gray, scale)

    def refine(self, gray: np.ndarray, obs: list[MarkerObservation],
               min_side_px: float | None = None) -> list[MarkerObservation]:
        """:meth:`MarkerSearch.refine`: the big markers' corners from their edges."""
        return self.search.refine(gray, obs, min_side_px)

    def predict_markers(self, t_image_s: float, q_follower_wxyz: np.ndarray | None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """:meth:`MarkerSearch.predict_markers` from the previous pose."""
        return self.search.predict_markers(self._last, self._last_q, t_image_s,
                                           q_follower_wxyz)

    def predict_rois(self, width_px: int, height_px: int, t_image_s: float,
                     q_follower_wxyz: np.ndarray | None
                     ) -> tuple[list[tuple[Box, float]], int] | None:
        """:meth:`MarkerSearch.predict_rois` from the previous pose."""
        return self.search.predict_rois(self._last, self._last_q, width_px, height_px,
                                        t_image_s, q_follower_wxyz)

    # ------------------------------------------------------------- the pose's steps
    def select(self, obs: list[MarkerObservation]) -> list[MarkerObservation]:
        """:meth:`PadPoseSolver.select`: the markers the PnP uses."""
        return self.solver.select(obs)

    def pose_from_observations(self, obs: list[MarkerObservation], t_image_s: float,
                               q_follower_wxyz: np.ndarray | None = None
                               ) -> PadDetection | None:
        """:meth:`PadPoseSolver.pose_from_observations` with the previous pose for continuity
        (read, not updated)."""
        return self.solver.pose_from_observations(obs, t_image_s, q_follower_wxyz, self._last)

    def fuse(self, obs: list[MarkerObservation], t_image_s: float,
             q_follower_wxyz: np.ndarray | None = None) -> PadDetection | None:
        """:meth:`pose_from_observations` that also remembers the pose for continuity."""
        if not obs:
            return None
        det = self.pose_from_observations(obs, t_image_s, q_follower_wxyz)
        if det is not None:
            self._remember(det, q_follower_wxyz)
        return det

    # ------------------------------------------------------------- one frame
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
        if self.search.predicted_side_px is not None:
            # tracking close in (markers too big for a region of interest): shrink as far as
            # keeps the smallest predicted marker ``coarse_target_px`` wide
            scale = min(scale, max(c.coarse_target_px / self.search.predicted_side_px, 0.25))
        if scale < 1.0:
            obs = self.observe_coarse(gray, scale)
            if len(obs) >= 2 or (obs and side_px(obs[0].corners_px) >=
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
        n = sum(side_px(o.corners_px) >= min_side_px for o in obs)
        return min(n, self.config.edge_refine_max_markers)

    def _remember(self, det: PadDetection, q_follower_wxyz: np.ndarray | None) -> None:
        self._last = det
        self._last_q = None if q_follower_wxyz is None else \
            quat_normalize(np.asarray(q_follower_wxyz, float))
