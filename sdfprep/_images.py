"""Decoding untrusted images (embedded JPEGs of a shard, dataset frames) with a pixel bound.

PIL allocates a decoded image from the width and height in its header, so a 140 kB PNG of
12000 x 12000 decodes to 432 MB of RGB (4.9 GB once a Dataset makes float32 of it).
``PIL.Image.MAX_IMAGE_PIXELS`` is a process-wide setting that only warns below twice its
value (179 M pixels). :func:`decode_image` reads the header, refuses more than
``max_pixels`` (default :data:`IMAGE_MAX_PIXELS`) or a size other than the one expected,
and only then decodes; only the formats sdfprep reads are tried (PIL's others include
plugins that run external programs, such as EPS through Ghostscript). Every failure,
including PIL's own refusals and decoder errors, is one typed error naming the image.
"""

from __future__ import annotations

import io
import os
import struct

from .errors import DatasetError, SdfprepError

#: Pixels (width x height) of an image decoded: 4096 x 4096. sdfprep's images are 256 x 256
#: crops, ObMan's 256 x 256 renders and DexYCB's 640 x 480 frames.
IMAGE_MAX_PIXELS = 4096 * 4096
#: The formats tried: sdfprep embeds JPEG, the datasets hold JPEG and PNG.
IMAGE_FORMATS = ("JPEG", "PNG")


def decode_image(data: bytes | str | os.PathLike, where: str, *, what: str = "image",
                 mode: str | None = "RGB", size: tuple[int, int] | None = None,
                 max_pixels: int = IMAGE_MAX_PIXELS,
                 error: type[SdfprepError] = DatasetError):
    """A decoded PIL image, its size checked from the header before any pixel is decoded.

    Parameters
    ----------
    data : bytes or path
        Encoded image bytes, or an image file.
    where : str
        The file (and sample) it comes from, for messages.
    what : str
        What the image is ("embedded image", "colour image"), for messages.
    mode : str or None
        PIL mode to convert to ("RGB"); None keeps the file's.
    size : (width, height), optional
        The only size accepted.
    max_pixels : int
        Most pixels accepted (default :data:`IMAGE_MAX_PIXELS`).
    error : SdfprepError subclass
        Raised, naming ``where``: not a JPEG or PNG, too many pixels, not of ``size``, or
        not decodable (truncated, corrupt, a decompression bomb PIL refuses).

    Returns
    -------
    PIL.Image.Image
        Loaded (independent of ``data``), in ``mode``.
    """
    from PIL import Image, UnidentifiedImageError

    src = io.BytesIO(data) if isinstance(data, (bytes, bytearray, memoryview)) else data
    try:
        with Image.open(src, formats=IMAGE_FORMATS) as im:
            w, h = im.size
            if size is not None and (w, h) != tuple(size):
                raise error(f"{where}: {what} is {w} x {h}, expected {size[0]} x {size[1]}")
            if w * h > max_pixels:
                raise error(f"{where}: {what} is {w} x {h} pixels, more than the {max_pixels} "
                            "an image may have; refusing to decode it")
            im.load()
            out = im.convert(mode) if mode is not None and im.mode != mode else im.copy()
    except SdfprepError:
        raise
    except FileNotFoundError:
        raise error(f"{where}: {what} not found") from None
    except (UnidentifiedImageError, Image.DecompressionBombError, OSError, ValueError,
            SyntaxError, EOFError, IndexError, TypeError, struct.error,
            MemoryError) as exc:
        # PIL's decoders raise all of these on corrupt input (SyntaxError for a bad PNG
        # chunk, struct.error for a truncated header)
        raise error(f"{where}: {what} is not a decodable image "
                    f"({type(exc).__name__}: {str(exc)[:200]})") from None
    return out


__all__ = ["IMAGE_MAX_PIXELS", "IMAGE_FORMATS", "decode_image"]
