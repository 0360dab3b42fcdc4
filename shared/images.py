"""The image codec of ``karel/camera/image`` (schema karel.image), shared by the camera and its consumers."""

from __future__ import annotations

import struct

import cv2
import numpy as np

from shared.messages import Image


def image_body(img: np.ndarray, encoding: str, jpeg_quality: int = 85) -> dict:
    """The karel.image body of a frame: raw pixels, JPEG bytes (lossy) or PNG bytes (lossless)."""
    if encoding in ("jpeg", "png"):
        params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if encoding == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
        ok, buf = cv2.imencode(".jpg" if encoding == "jpeg" else ".png", img, params)
        data = buf.tobytes()
    else:
        encoding = "mono8" if img.ndim == 2 else "bgr8"
        data = np.ascontiguousarray(img).tobytes()
    return {"encoding": encoding, "width": int(img.shape[1]), "height": int(img.shape[0]), "data": data}


def decode_image(image: Image | dict) -> np.ndarray:
    """Pixels of a karel.image message or body (grey or BGR); ValueError when they do not decode.

    A compressed file must say, in its own header, the width and height the message's header says (read
    before any pixel is unpacked): a few hundred kB of PNG can unpack into gigabytes."""
    img = Image.from_body(0, image) if isinstance(image, dict) else image
    if img.encoding in ("jpeg", "png"):
        size = file_size(img.data, img.encoding)
        if size != (img.width, img.height):
            raise ValueError(f"the {img.encoding} file's size {size} is not the header's {img.width}x{img.height}")
        try:
            out = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_UNCHANGED)
        except cv2.error as exc:
            raise ValueError(f"image bytes do not decode: {exc}") from None
        if out is None or out.shape[:2] != (img.height, img.width):
            raise ValueError("image bytes do not decode")
        return out
    channels = 3 if img.encoding == "bgr8" else 1
    arr = np.frombuffer(img.data, np.uint8)
    if arr.size != img.width * img.height * channels:
        raise ValueError("image size does not match its header")
    return arr.reshape((img.height, img.width) if channels == 1 else (img.height, img.width, 3))


_JPEG_FRAMES = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}   # SOFn markers


def file_size(data: bytes, encoding: str) -> tuple[int, int] | None:
    """(width, height) from a PNG's IHDR or a JPEG's frame header, without decoding; None if there is none."""
    if encoding == "png":
        if len(data) < 24 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
            return None
        return struct.unpack(">II", data[16:24])
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 4 <= len(data):                       # marker segments: FF, kind, 2-byte length (incl. itself)
        if data[i] != 0xFF:
            return None
        kind = data[i + 1]
        if kind == 0xFF:                            # fill byte
            i += 1
            continue
        if kind in (0xD8, 0x01) or 0xD0 <= kind <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2:i + 4])
        if kind in _JPEG_FRAMES:
            if i + 9 > len(data):
                return None
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return width, height
        if kind == 0xDA or length < 2:              # scan data before any frame header
            return None
        i += 2 + length
    return None
