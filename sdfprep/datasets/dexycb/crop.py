"""The DexYCB training crop: a square box centred on the projected wrist, and its intrinsics.

Full image: 640 x 480 colour (pixels, OpenCV convention: pixel centres at integers). Crop:
:data:`~sdfprep.datasets.dexycb.config.CROP_SIZE` pixels square, black outside the image,
resized to :data:`~sdfprep.datasets.dexycb.config.OUT_SIZE`.
"""

from __future__ import annotations

import numpy as np

from .config import CROP_SIZE, OUT_SIZE


def crop_geometry(K, wrist_xyz, crop_size: int = CROP_SIZE, out_size: int = OUT_SIZE):
    """Crop box centred on the projected wrist and the crop's intrinsics.

    Parameters
    ----------
    K : (3, 3) float
        Full-image pixel intrinsics (OpenCV convention: pixel centres at integers).
    wrist_xyz : (3,) float
        Wrist joint in the camera frame, metres.

    Returns
    -------
    origin : (2,) float64
        Full-image pixel coordinates ``(x0, y0)`` of the crop's pixel (0, 0) before resizing;
        crop pixel ``(u, v)`` of the resized image samples full-image point
        ``(x0 + u * crop_size / out_size, y0 + v * crop_size / out_size)``.
    K_crop : (3, 3) float64
        ``diag(s, s, 1) @ [[1, 0, -x0], [0, 1, -y0], [0, 0, 1]] @ K`` with
        ``s = out_size / crop_size``: the wrist projects to ``(out_size/2, out_size/2)``.
    centred : bool
        False when the wrist is not in front of the camera (z <= 1 mm or not finite); the
        crop is then centred on the image centre ``(K[0, 2], K[1, 2])``.
    """
    K = np.asarray(K, dtype=np.float64)
    w = np.asarray(wrist_xyz, dtype=np.float64)
    if np.all(np.isfinite(w)) and w[2] > 1e-3:
        p = K @ w
        centre = p[:2] / p[2]
        centred = True
    else:
        centre = K[:2, 2].copy()
        centred = False
    origin = centre - 0.5 * crop_size
    s = out_size / crop_size
    shift = np.array([[1.0, 0.0, -origin[0]], [0.0, 1.0, -origin[1]], [0.0, 0.0, 1.0]])
    K_crop = np.diag([s, s, 1.0]) @ shift @ K
    return origin, K_crop, centred


def render_crop(image, origin, crop_size: int = CROP_SIZE, out_size: int = OUT_SIZE):
    """Resample the crop (bilinear, black outside the image), exactly matching
    :func:`crop_geometry`'s intrinsics.

    Parameters
    ----------
    image : PIL.Image.Image
        RGB full image.
    origin : (2,) float
        From :func:`crop_geometry`.

    Returns
    -------
    PIL.Image.Image
        ``out_size`` x ``out_size`` RGB.
    """
    from PIL import Image

    a = crop_size / out_size
    # PIL samples input corner coordinate a * (j + 0.5) + c for output pixel j; we want the
    # input pixel-centre coordinate x0 + a * j, i.e. corner coordinate x0 + a * j + 0.5.
    cx = float(origin[0]) + 0.5 - 0.5 * a
    cy = float(origin[1]) + 0.5 - 0.5 * a
    resample = getattr(Image, "Resampling", Image).BILINEAR
    affine = getattr(Image, "Transform", Image).AFFINE
    return image.transform((out_size, out_size), affine, (a, 0.0, cx, 0.0, a, cy),
                           resample=resample, fillcolor=(0, 0, 0))


__all__ = ["crop_geometry", "render_crop"]
