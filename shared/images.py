"""The image codec of ``karel/camera/image`` (schema karel.image), shared by the camera and its consumers."""

from __future__ import annotations

import cv2
import numpy as np


def image_body(img: np.ndarray, encoding: str) -> dict:
    """The karel.image body of a frame: raw pixels, or JPEG bytes."""
    if encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        data = buf.tobytes()
    else:
        encoding = "mono8" if img.ndim == 2 else "bgr8"
        data = np.ascontiguousarray(img).tobytes()
    return {"encoding": encoding, "width": int(img.shape[1]), "height": int(img.shape[0]), "data": data}


def decode_image(body: dict) -> np.ndarray:
    """Pixels of a karel.image body (grey or BGR)."""
    enc = body["encoding"]
    if enc in ("jpeg", "png"):
        img = cv2.imdecode(np.frombuffer(body["data"], np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError("image bytes do not decode")
        return img
    channels = 3 if enc == "bgr8" else 1
    arr = np.frombuffer(body["data"], np.uint8)
    if arr.size != body["width"] * body["height"] * channels:
        raise ValueError("image size does not match its header")
    shape = (body["height"], body["width"]) if channels == 1 else (body["height"], body["width"], 3)
    return arr.reshape(shape)
