"""Uploaded images: PNG or JPEG only, size checked from the header before the pixels are decoded."""

from __future__ import annotations

import io

from PIL import Image, UnidentifiedImageError

FORMATS = ("PNG", "JPEG")
# Declared part types accepted besides the real check of the bytes: some clients send no type or a generic one.
CONTENT_TYPES = ("image/png", "image/jpeg", "image/jpg", "application/octet-stream", "")


class ImageRejected(Exception):
    """An upload the server refuses: ``status`` (413 too large, 415 not a PNG/JPEG) and a one-line message."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def check_content_type(content_type: str | None) -> None:
    declared = (content_type or "").split(";")[0].strip().lower()
    if declared not in CONTENT_TYPES:
        raise ImageRejected(415, f"the image part is declared as {declared!r}; send a PNG or JPEG file "
                                 f"(content type image/png or image/jpeg)")


def decode_image(data: bytes, max_side: int) -> Image.Image:
    """PNG/JPEG bytes -> an RGB PIL image, refusing anything wider or taller than ``max_side`` pixels.

    ``Image.open`` parses the header only, so the declared size is checked before the pixels are
    allocated; Pillow's own decompression-bomb check (an error above ~179 MP) is a second guard.
    """
    if not data:
        raise ImageRejected(415, "the image file is empty; send a PNG or JPEG file")
    try:
        image = Image.open(io.BytesIO(data), formats=FORMATS)  # no other decoder is ever tried
    except Image.DecompressionBombError as error:
        raise ImageRejected(413, f"the image declares too many pixels ({error}); send at most "
                                 f"{max_side}x{max_side} pixels") from None
    except (UnidentifiedImageError, OSError, ValueError):
        raise ImageRejected(415, "the image is not a PNG or JPEG file; send the camera frame as PNG or JPEG") from None
    width, height = image.size
    if width > max_side or height > max_side:
        raise ImageRejected(413, f"the image is {width}x{height} pixels, above the limit of {max_side} a side; "
                                 f"downscale it before sending")
    if width < 1 or height < 1:
        raise ImageRejected(415, f"the image has no pixels ({width}x{height}); send a PNG or JPEG camera frame")
    try:
        image.load()
        return image.convert("RGB")
    except (OSError, ValueError, SyntaxError) as error:  # truncated or corrupt data after a valid header
        raise ImageRejected(415, f"the {image.format} image could not be decoded ({error}); send a complete "
                                 f"PNG or JPEG file") from None
