"""Image and depth file reading with errors that name the file."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from cml.data.errors import DataError


def read_image(path: str | Path) -> np.ndarray:
    """Read a colour image.

    Returns:
        image (H, W, 3) uint8 RGB.

    Raises:
        DataError: when the file is missing, empty or cannot be decoded.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(p, "image file not found")
    data = np.fromfile(str(p), dtype=np.uint8)
    if data.size == 0:
        raise DataError(p, "image file is empty")
    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if img is None:
        raise DataError(p, "image file is corrupt or not an image (OpenCV could not decode it)")
    return np.ascontiguousarray(img[:, :, ::-1])


def read_depth(path: str | Path) -> np.ndarray:
    """Read a 16-bit depth PNG in millimetres.

    Returns:
        depth (H, W) float32 metres, 0 where invalid.

    Raises:
        DataError: when the file is missing, corrupt, or not single-channel 16-bit.
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(p, "depth file not found")
    raw = cv2.imdecode(np.fromfile(str(p), dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise DataError(p, "depth file is corrupt or not an image")
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise DataError(p, f"depth must be a single-channel uint16 PNG in mm, got {raw.dtype} shape {raw.shape}")
    return raw.astype(np.float32) / 1000.0


def write_depth(path: str | Path, depth_m: np.ndarray) -> None:
    """Write (H, W) float metres as a uint16 millimetre PNG (0 = invalid)."""
    mm = np.clip(np.nan_to_num(depth_m, nan=0.0) * 1000.0 + 0.5, 0, 65535).astype(np.uint16)
    if not cv2.imwrite(str(path), mm):
        raise OSError(f"{path}: could not write depth PNG")
