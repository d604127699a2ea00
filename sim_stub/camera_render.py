"""The follower camera's view of the landing pad, rendered from true poses with OpenCV.

The pad (or any flat printed target, e.g. a ChArUco board) is a texture on a plane. One frame
is a single ``cv2.warpPerspective`` of that texture through the plane→image homography
``H = K [r1 r2 t] A`` (``A``: texel → plane metres, ``[r1 r2 t]``: plane → camera), followed by
the optional lens distortion (one ``cv2.remap`` with a map computed once), exposure change,
motion blur and sensor noise. A mip-map of the texture (box-filtered halvings) is chosen so a
texel is never larger than the pixel footprint on the nearest part of the plane, which keeps
marker edges free of aliasing from 3 m down to 0.1 m.

Frames follow ``mocap/scene/pad.py``: world ENU, body FLU, camera OpenCV (x right, y down, z
forward),
pad frame z up out of its face. This module makes images; detecting them is the app's job.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np

from mocap.base.frames import quat_normalize, quat_to_rotmat
from mocap.base.tomlconf import bounds
from mocap.scene.pad import PAD_TEXEL_M, CameraModel, PadLayout, pad_image

_MIN_DEPTH_M = 1e-3


@dataclass(frozen=True)
class RenderEffects:
    """Image degradations. Grey levels are 0..255; all default to a clean image."""

    background_grey: int = field(default=128, metadata=bounds(0, 255))
    exposure_gain: float = field(default=1.0, metadata=bounds(0.05, 10.0))
    exposure_offset_grey: float = field(default=0.0, metadata=bounds(-255.0, 255.0))
    noise_sigma_grey: float = field(default=0.0, metadata=bounds(0.0, 100.0))
    blur_length_px: float = field(default=0.0, metadata=bounds(0.0, 100.0))  # motion blur
    blur_angle_rad: float = 0.0  # direction of the motion blur in the image


@dataclass(frozen=True)
class RenderedFrame:
    """One grey 8-bit image and the time it was captured (the time of the poses given)."""

    image: np.ndarray
    t_capture_s: float


@dataclass(frozen=True)
class PlanarTexture:
    """A printed flat target: mip-map ``levels`` (level k has texels 2^k times the finest) and
    ``a_plane_texel0``, the 3×3 affine map from finest-level texel coordinates (pixel centres at
    integers) to plane coordinates in metres (homogeneous 2-D)."""

    levels: tuple[np.ndarray, ...]
    a_plane_texel0: np.ndarray
    texel0_m: float
    corners_plane_m: np.ndarray  # (4, 3) corners of the printed area, plane frame, z = 0

    @staticmethod
    def from_image(image: np.ndarray, a_plane_texel0: np.ndarray, texel0_m: float,
                   min_side_px: int = 8) -> PlanarTexture:
        """Mip-map an 8-bit grey image printed on a plane; ``a_plane_texel0`` places it."""
        levels = [np.ascontiguousarray(image, dtype=np.uint8)]
        while min(levels[-1].shape) >= 2 * min_side_px:
            img = levels[-1]
            h, w = (img.shape[0] // 2) * 2, (img.shape[1] // 2) * 2
            levels.append(cv2.resize(img[:h, :w], (w // 2, h // 2), interpolation=cv2.INTER_AREA))
        h0, w0 = image.shape
        uv = np.array([[-0.5, -0.5, 1.0], [w0 - 0.5, -0.5, 1.0], [w0 - 0.5, h0 - 0.5, 1.0],
                       [-0.5, h0 - 0.5, 1.0]])
        xy = uv @ np.asarray(a_plane_texel0, dtype=float).T
        corners = np.column_stack([xy[:, :2] / xy[:, 2:], np.zeros(4)])
        return PlanarTexture(tuple(levels), np.asarray(a_plane_texel0, dtype=float),
                             float(texel0_m), corners)

    def level_map(self, k: int) -> np.ndarray:
        """Texel of level ``k`` → plane metres (a level-k texel centre is the mean of its 2^k
        finest texels)."""
        s = float(2 ** k)
        return self.a_plane_texel0 @ np.array([[s, 0.0, (s - 1) / 2], [0.0, s, (s - 1) / 2],
                                               [0.0, 0.0, 1.0]])


@functools.lru_cache(maxsize=8)
def pad_texture(layout: PadLayout, texel_m: float = PAD_TEXEL_M) -> PlanarTexture:
    """The pad as a mip-mapped texture in the pad frame (origin = landing point)."""
    x0, _, _, y1 = layout.extent_m()
    a = np.array([[texel_m, 0.0, x0 + 0.5 * texel_m], [0.0, -texel_m, y1 - 0.5 * texel_m],
                  [0.0, 0.0, 1.0]])
    return PlanarTexture.from_image(pad_image(layout, texel_m), a, texel_m)


def camera_pose_world(camera: CameraModel, p_follower_enu_m: np.ndarray,
                      q_follower_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation (camera → world ENU) of the camera of a follower whose body
    FLU → ENU attitude is ``q_follower_wxyz`` (scalar-first)."""
    r_wb = quat_to_rotmat(quat_normalize(np.asarray(q_follower_wxyz, dtype=float)))
    p_wc = np.asarray(p_follower_enu_m, dtype=float) + r_wb @ camera.t_body_cam
    return p_wc, r_wb @ camera.r_body_cam


@functools.lru_cache(maxsize=4)
def _distortion_maps(camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """For each distorted pixel, where it lies in the ideal pinhole image (for ``cv2.remap``)."""
    u, v = np.meshgrid(np.arange(camera.width_px, dtype=np.float32),
                       np.arange(camera.height_px, dtype=np.float32))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    k = camera.camera_matrix
    # The default 5 iterations leave ~0.1 px errors in the corners of a strong lens.
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
    und = cv2.undistortPoints(pts, k, camera.dist_coeffs, R=None, P=k, criteria=crit)
    und = und.reshape(camera.height_px, camera.width_px, 2)
    return np.ascontiguousarray(und[..., 0]), np.ascontiguousarray(und[..., 1])


@functools.lru_cache(maxsize=16)
def _blur_kernel(length_px: float, angle_rad: float) -> np.ndarray:
    n = int(np.ceil(length_px)) | 1
    kernel = np.zeros((n, n), np.float32)
    c = (n - 1) / 2.0
    d = np.array([np.cos(angle_rad), np.sin(angle_rad)]) * length_px / 2.0
    cv2.line(kernel, (int(round((c - d[0]) * 16)), int(round((c - d[1]) * 16))),
             (int(round((c + d[0]) * 16)), int(round((c + d[1]) * 16))), 1.0, 1, cv2.LINE_AA,
             shift=4)
    return kernel / kernel.sum()


def render_plane(texture: PlanarTexture, camera: CameraModel, r_cam_plane: np.ndarray,
                 t_cam_plane_m: np.ndarray, background_grey: int = 128) -> np.ndarray:
    """Ideal (pinhole, clean) view of ``texture`` whose plane frame is at ``t_cam_plane_m`` with
    rotation ``r_cam_plane`` (plane → camera), both in the OpenCV camera frame."""
    w, h = camera.width_px, camera.height_px
    r = np.asarray(r_cam_plane, dtype=float)
    t = np.asarray(t_cam_plane_m, dtype=float)
    depth = texture.corners_plane_m @ r[2] + t[2]
    if np.all(depth <= _MIN_DEPTH_M):
        return np.full((h, w), background_grey, np.uint8)
    # Depth is affine over the plane, so its minimum over the print is at a corner.
    f = min(camera.fx_px, camera.fy_px)
    footprint_m = max(float(depth[depth > _MIN_DEPTH_M].min()), _MIN_DEPTH_M) / f
    k = int(np.clip(np.floor(np.log2(max(footprint_m / texture.texel0_m, 1.0))), 0,
                    len(texture.levels) - 1))
    hom = camera.camera_matrix @ np.column_stack([r[:, 0], r[:, 1], t]) @ texture.level_map(k)
    img = cv2.warpPerspective(texture.levels[k], hom, (w, h), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=int(background_grey))
    if np.any(depth <= 0.0):
        # Part of the plane is behind the camera: the homography mirrors it into the image.
        # Keep the pixels whose ray meets the plane in front (ray parameter > 0).
        n = r[:, 2]
        a = n @ np.linalg.inv(camera.camera_matrix)  # n · K^-1 [u, v, 1]
        u = np.arange(w, dtype=np.float32)
        v = np.arange(h, dtype=np.float32)[:, None]
        behind = (a[0] * u + a[1] * v + a[2]) * float(n @ t) <= 0.0
        img[behind] = background_grey
    return img


def apply_effects(img: np.ndarray, effects: RenderEffects, rng: np.random.Generator | None
                  ) -> np.ndarray:
    """Exposure, motion blur and noise, in that order (noise is added after the optics)."""
    out = img
    if effects.exposure_gain != 1.0 or effects.exposure_offset_grey != 0.0:
        out = cv2.convertScaleAbs(out, alpha=effects.exposure_gain,
                                  beta=effects.exposure_offset_grey)
    if effects.blur_length_px >= 1.0:
        out = cv2.filter2D(out, -1, _blur_kernel(effects.blur_length_px, effects.blur_angle_rad))
    if effects.noise_sigma_grey > 0.0:
        if rng is None:
            raise ValueError("noise_sigma_grey > 0 needs a numpy Generator (rng) for "
                             "reproducible frames")
        noise = rng.standard_normal(out.shape, dtype=np.float32) * effects.noise_sigma_grey
        out = np.clip(out.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    return out


class CameraRenderer:
    """Renders the follower camera's view of the pad on the carrier.

    ``render(t_s, p_follower, q_follower, p_pad, q_pad)`` takes world ENU positions and
    scalar-first body→world quaternions (follower body FLU; pad frame z up) and returns a
    :class:`RenderedFrame` stamped ``t_s``. Deterministic for a given ``rng`` seed.
    """

    def __init__(self, camera: CameraModel | None = None, layout: PadLayout | None = None,
                 effects: RenderEffects | None = None,
                 rng: np.random.Generator | None = None,
                 texture: PlanarTexture | None = None) -> None:
        self.camera = camera or CameraModel()
        self.layout = layout or PadLayout()
        self.effects = effects or RenderEffects()
        self.rng = rng
        # Another flat target (a calibration board) may stand in for the pad.
        self.texture = texture or pad_texture(self.layout)

    def render_relative(self, t_s: float, r_cam_pad: np.ndarray, t_cam_pad_m: np.ndarray,
                        effects: RenderEffects | None = None) -> RenderedFrame:
        """Frame from the pad pose in the camera frame (pad → camera rotation, translation)."""
        eff = effects or self.effects
        img = render_plane(self.texture, self.camera, r_cam_pad, t_cam_pad_m,
                           eff.background_grey)
        if self.camera.has_distortion:
            mx, my = _distortion_maps(self.camera)
            img = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                            borderValue=eff.background_grey)
        return RenderedFrame(apply_effects(img, eff, self.rng), float(t_s))

    def render(self, t_s: float, p_follower_enu_m: np.ndarray, q_follower_wxyz: np.ndarray,
               p_pad_enu_m: np.ndarray, q_pad_wxyz: np.ndarray,
               effects: RenderEffects | None = None) -> RenderedFrame:
        """Frame from true world poses of the follower (body) and the pad."""
        p_wc, r_wc = camera_pose_world(self.camera, p_follower_enu_m, q_follower_wxyz)
        r_wp = quat_to_rotmat(quat_normalize(np.asarray(q_pad_wxyz, dtype=float)))
        r_cp = r_wc.T @ r_wp
        t_cp = r_wc.T @ (np.asarray(p_pad_enu_m, dtype=float) - p_wc)
        return self.render_relative(t_s, r_cp, t_cp, effects)
