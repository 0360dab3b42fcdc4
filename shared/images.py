"""The image codec of ``karel/camera/image`` (schema karel.image), shared by the camera and its consumers."""

from __future__ import annotations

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
    """Pixels of a karel.image message or body (grey or BGR); ValueError when they do not decode."""
    img = Image.from_body(0, image) if isinstance(image, dict) else image
    if img.encoding in ("jpeg", "png"):
        out = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if out is None:
            raise ValueError("image bytes do not decode")
        return out
    channels = 3 if img.encoding == "bgr8" else 1
    arr = np.frombuffer(img.data, np.uint8)
    if arr.size != img.width * img.height * channels:
        raise ValueError("image size does not match its header")
    return arr.reshape((img.height, img.width) if channels == 1 else (img.height, img.width, 3))
