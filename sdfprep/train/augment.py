"""In-plane rotation augmentation (the paper's): a rotation about the camera's optical axis.

All functions are numpy/Pillow only (no torch). :func:`rotation_z` and :func:`left_multiply_z`
run once per item in the Dataset and stay hand-written: scipy's
``Rotation.from_euler("z", a).as_matrix()`` and ``(Rotation.from_euler("z", a) *
Rotation.from_rotvec(v)).as_rotvec()`` agree to 1e-15 but took about 25 us and 59 us per call
against 2.4 us and 2.1 us here (measured on one CPU core); the tests compare both with scipy.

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

import math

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


def pillow_affine(K: np.ndarray, R: np.ndarray) -> tuple:
    """Pillow ``Image.transform(AFFINE)`` coefficients of the image map of ``R``.

    Pillow maps each output pixel to an input position and samples at pixel-corner
    coordinates (the centre of pixel ``j`` is ``j + 0.5``), so with ``q = u + 0.5`` the
    coefficients are those of ``q_in = B (q_out - h) + b + h`` where ``[B | b]`` is
    ``A^-1`` and ``h = (0.5, 0.5)``.
    """
    Binv = np.linalg.inv(image_map(K, R))
    h = np.array([0.5, 0.5])
    M = Binv[:2, :2]
    t = Binv[:2, 2] + h - M @ h
    return (M[0, 0], M[0, 1], t[0], M[1, 0], M[1, 1], t[1])


def rotate_image(image, K: np.ndarray, R: np.ndarray, fill: int = 0):
    """Warp an image so it shows the scene rotated by ``R`` about the optical axis.

    Parameters
    ----------
    image : (H, W, 3) or (H, W) uint8 array, or a PIL image
    K : (3, 3) intrinsics of ``image`` (pixels)
    R : (3, 3) rotation about the camera z axis (:func:`rotation_z`)
    fill : int
        Value of pixels that come from outside the input.

    Returns
    -------
    The same kind as ``image`` (array or PIL image), bilinear resampling. A point at OpenCV
    pixel ``u`` moves to ``A u`` (:func:`image_map`).
    """
    from PIL import Image

    is_array = isinstance(image, np.ndarray)
    im = Image.fromarray(np.ascontiguousarray(image)) if is_array else image
    bands = len(im.getbands())
    out = im.transform(im.size, Image.Transform.AFFINE, pillow_affine(K, R),
                       resample=Image.Resampling.BILINEAR,
                       fillcolor=(fill,) * bands if bands > 1 else fill)
    return np.asarray(out) if is_array else out


def left_multiply_z(angle: float, rotvec) -> np.ndarray:
    """Axis-angle (3,) float64 of ``rotation_z(angle) @ Rodrigues(rotvec)``, composed as
    quaternions (the result has an angle in [0, pi]). Scalar math: it runs once per item."""
    x, y, z = (float(c) for c in rotvec)
    a = math.sqrt(x * x + y * y + z * z)
    if a < 1e-12:  # q = (1, v/2): first order, exact in the limit
        w, x, y, z = 1.0, 0.5 * x, 0.5 * y, 0.5 * z
    else:
        k = math.sin(0.5 * a) / a
        w, x, y, z = math.cos(0.5 * a), k * x, k * y, k * z
    cz, sz = math.cos(0.5 * angle), math.sin(0.5 * angle)
    # (cz, 0, 0, sz) * (w, x, y, z)
    w, x, y, z = cz * w - sz * z, cz * x - sz * y, cz * y + sz * x, cz * z + sz * w
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:
        n = -n
    w, x, y, z = w / n, x / n, y / n, z / n
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])
    f = 2.0 * math.atan2(s, w) / s
    return np.array([f * x, f * y, f * z])


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera-frame points (n, 3) to OpenCV pixels (n, 2)."""
    p = np.asarray(points_cam, np.float64) @ np.asarray(K, np.float64).T
    return p[:, :2] / p[:, 2:3]
