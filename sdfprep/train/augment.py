"""In-plane rotation augmentation (the paper's): a rotation about the camera's optical axis.

All functions are numpy/Pillow only (no torch).

A rotation by ``angle`` about the camera z axis is ``R = [[c, -s, 0], [s, c, 0], [0, 0, 1]]``
(``c = cos(angle)``, ``s = sin(angle)``), applied to camera-frame coordinates: ``x' = R x``.
Because the axis passes through the camera centre:

* wrist-frame coordinates (camera axes, origin at the wrist) rotate the same way:
  ``(R x - R w) = R (x - w)``; distances (SDFs) are unchanged;
* the image is transformed by the pixel-space map ``A = K R K^-1``. For a rotation about the
  optical axis ``A`` is affine (its last row is ``[0, 0, 1]``): it is a rotation about the
  principal point ``(cx, cy)`` (exactly a rotation when ``fx == fy``), so a camera-frame point
  ``x`` projecting to pixel ``u`` has ``R x`` projecting to ``A u``;
* the MANO global rotation is left-multiplied: ``R_global' = R R_global``; object rotations
  likewise.

Pixel convention: OpenCV's (pixel ``(i, j)``'s centre is at ``u = j, v = i``), matching the
intrinsics stored in the shards.
"""

from __future__ import annotations

import numpy as np


def rotation_z(angle: float) -> np.ndarray:
    """(3, 3) float64 rotation by ``angle`` radians about the camera z (optical) axis."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def image_map(K: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(3, 3) float64 pixel map ``A = K R K^-1`` of a rotation ``R`` about the optical axis
    (homogeneous OpenCV pixels ``[u, v, 1]``)."""
    K = np.asarray(K, np.float64)
    return K @ np.asarray(R, np.float64) @ np.linalg.inv(K)


def rotate_points_2d(uv: np.ndarray, K: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Apply the image map of ``R`` to pixel coordinates ``uv`` (n, 2) (OpenCV pixels)."""
    A = image_map(K, R)
    uv = np.asarray(uv, np.float64)
    return uv @ A[:2, :2].T + A[:2, 2]


def rotate_image(image: np.ndarray, K: np.ndarray, R: np.ndarray, fill: int = 0) -> np.ndarray:
    """Warp an image so it shows the scene rotated by ``R`` about the optical axis.

    Parameters
    ----------
    image : (H, W, 3) or (H, W) uint8
    K : (3, 3) intrinsics of ``image`` (pixels)
    R : (3, 3) rotation about the camera z axis (:func:`rotation_z`)
    fill : int
        Value of pixels that come from outside the input.

    Returns
    -------
    (H, W[, 3]) uint8, bilinear resampling. A point at OpenCV pixel ``u`` moves to ``A u``
    (:func:`image_map`).
    """
    from PIL import Image

    A = image_map(K, R)
    B = np.linalg.inv(A)  # output pixel -> input pixel, OpenCV convention
    # Pillow samples at pixel-corner coordinates (centre of pixel j at j + 0.5): q = u + 0.5.
    h = np.array([0.5, 0.5])
    M = B[:2, :2]
    t = B[:2, 2] + h - M @ h
    im = Image.fromarray(np.ascontiguousarray(image))
    out = im.transform(im.size, Image.Transform.AFFINE,
                       (M[0, 0], M[0, 1], t[0], M[1, 0], M[1, 1], t[1]),
                       resample=Image.Resampling.BILINEAR,
                       fillcolor=(fill,) * len(im.getbands()) if len(im.getbands()) > 1 else fill)
    return np.asarray(out)


def left_multiply_axis_angle(R: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """Axis-angle (3,) of ``R @ Rodrigues(rotvec)`` (float64)."""
    from scipy.spatial.transform import Rotation

    return (Rotation.from_matrix(np.asarray(R, np.float64))
            * Rotation.from_rotvec(np.asarray(rotvec, np.float64))).as_rotvec()


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera-frame points (n, 3) to OpenCV pixels (n, 2)."""
    p = np.asarray(points_cam, np.float64) @ np.asarray(K, np.float64).T
    return p[:, :2] / p[:, 2:3]
