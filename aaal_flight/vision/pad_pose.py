"""The pad's pose from its markers' corners: one PnP over all of them, the flip rejected.

Given the corners of the pad markers seen (:mod:`aaal_flight.vision.marker_search`): one PnP
over *all* of them with the pad geometry (``mocap/scene/pad.py``), so whichever markers are in
view fuse into one pad pose → two-solution flip rejection → Levenberg–Marquardt refinement →
pose in the camera frame and, through the camera→body extrinsics, in the follower body frame,
stamped with the image time.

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
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from aaal_flight.vision.detector_config import DetectorConfig
from aaal_flight.vision.marker_search import MarkerObservation
from mocap.base.frames import quat_normalize, quat_to_rotmat, rotmat_to_quat
from mocap.scene.pad import CameraModel, PadLayout

FlipChoice = Literal["single", "ratio", "continuity", "gravity", "ambiguous"]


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



def _rms(obj: np.ndarray, img: np.ndarray, rvec: np.ndarray, tvec: np.ndarray,
         camera: CameraModel) -> float:
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.camera_matrix, camera.dist_coeffs)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


class PadPoseSolver:
    """Fuses marker observations into one pad pose; the previous accepted pose (for the flip
    continuity check) is an argument, so the solver keeps no state between frames."""

    def __init__(self, camera: CameraModel, layout: PadLayout, config: DetectorConfig) -> None:
        self.camera, self.layout, self.config = camera, layout, config
        self.corners = {m.id: m.corners_pad_m() for m in layout.markers}
        # fusion order: the biggest first, then nearest the landing point
        self._rank = {m.id: (-m.size_m, math.hypot(m.x_m, m.y_m)) for m in layout.markers}

    def select(self, obs: list[MarkerObservation]) -> list[MarkerObservation]:
        """The markers the PnP uses: all, or the ``max_markers_fused`` biggest (on the pad),
        then nearest the landing point."""
        k = self.config.max_markers_fused
        if k == 0 or len(obs) <= k:
            return obs
        return sorted(obs, key=lambda o: self._rank[o.marker_id])[:k]

    def pose_from_observations(self, obs: list[MarkerObservation], t_image_s: float,
                               q_follower_wxyz: np.ndarray | None = None,
                               last: PadDetection | None = None) -> PadDetection | None:
        """Fuse the observed markers into one pad pose (see module doc); ``last``: the
        previous accepted pose, for the continuity check."""
        obs = self.select(obs)
        cam = self.camera
        k, dist = cam.camera_matrix, cam.dist_coeffs
        obj = np.concatenate([self.corners[o.marker_id] for o in obs])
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
        idx, choice, ratio = self._choose(sols, errs_px, t_image_s, q_follower_wxyz, last,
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
                last: PadDetection | None, ratio_min: float) -> tuple[int, FlipChoice, float]:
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
