"""The crop-and-normalise rule (docs/preprocessing.md), numpy reference implementation.

Mirrors vision/src/preprocess.rs operation for operation (same f64 arithmetic, same
order), so that depth and mask outputs are bit-identical and RGB within one grey level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CROP_SIZE = 224
FEATURE_STRIDE = 8
DEPTH_MODES = ("template", "basic", "masked")


@dataclass(frozen=True)
class CropWindow:
    """A square window in source pixel coordinates (pixel centres at integers).

    The window covers ``[left, left + side] x [top, top + side]``; source pixel ``i``
    covers ``[i - 0.5, i + 0.5]``.
    """

    left: float
    top: float
    side: float

    @staticmethod
    def from_bbox(bbox) -> "CropWindow":
        """The crop window of a BOP box ``[x, y, w, h]`` (``w = x_max - x_min``)."""
        x, y, w, h = (int(v) for v in bbox)
        if w < 0 or h < 0:
            raise ValueError(f"bad box {list(bbox)}: negative width or height")
        cx = x + w / 2.0
        cy = y + h / 2.0
        side = float(max(w, h) + 1)
        return CropWindow(cx - side / 2.0, cy - side / 2.0, side)

    def source_coords(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Source x (per output column) and y (per output row) of output pixel centres."""
        scale = self.side / n
        u = np.arange(n, dtype=np.float64)
        xs = self.left + (u + 0.5) * scale
        ys = self.top + (u + 0.5) * scale
        return xs, ys


def _nearest_index(coords: np.ndarray, size: int) -> np.ndarray:
    """Nearest source index per coordinate (halves round up), -1 where outside."""
    idx = np.floor(coords + 0.5).astype(np.int64)
    idx[(idx < 0) | (idx >= size)] = -1
    return idx


def crop_nearest(img: np.ndarray, win: CropWindow, n: int) -> np.ndarray:
    """Nearest-neighbour crop of a 2-D array (depth or mask); outside the image -> 0."""
    h, w = img.shape[:2]
    xs, ys = win.source_coords(n)
    xi = _nearest_index(xs, w)
    yi = _nearest_index(ys, h)
    out = np.zeros((n, n) + img.shape[2:], dtype=img.dtype)
    vy = yi >= 0
    vx = xi >= 0
    out[np.ix_(vy, vx)] = img[np.ix_(yi[vy], xi[vx])]
    return out


def crop_rgb(rgb: np.ndarray, win: CropWindow, n: int) -> np.ndarray:
    """Bilinear crop of an HxWx3 uint8 image; neighbours outside the image count as 0.

    Result = floor(v + 0.5) clamped to 0..255, uint8.
    """
    h, w = rgb.shape[:2]
    xs, ys = win.source_coords(n)
    x0 = np.floor(xs)
    y0 = np.floor(ys)
    fx = xs - x0
    fy = ys - y0
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    src = rgb.astype(np.float64)
    pad = np.zeros((h + 2, w + 2, rgb.shape[2]), dtype=np.float64)
    pad[1:-1, 1:-1] = src

    def idx(i, size):
        # Index into the padded image; anything outside maps to a zero border cell.
        j = i + 1
        return np.where((i < 0) | (i >= size), 0, j)

    xa, xb = idx(x0, w), idx(x0 + 1, w)
    ya, yb = idx(y0, h), idx(y0 + 1, h)
    p00 = pad[np.ix_(ya, xa)]
    p01 = pad[np.ix_(ya, xb)]
    p10 = pad[np.ix_(yb, xa)]
    p11 = pad[np.ix_(yb, xb)]
    fxx = fx[None, :, None]
    fyy = fy[:, None, None]
    top = p00 * (1.0 - fxx) + p01 * fxx
    bot = p10 * (1.0 - fxx) + p11 * fxx
    v = top * (1.0 - fyy) + bot * fyy
    return np.clip(np.floor(v + 0.5), 0, 255).astype(np.uint8)


def normalise_depth(depth_crop: np.ndarray, mask_crop: np.ndarray | None) -> np.ndarray:
    """Depth crop (float mm, 0 = none) to uint8: near 255, far 1, invalid 0.

    Valid pixels: depth > 0 (and mask != 0 when a mask is given). With d_min, d_max over
    the valid pixels: v = floor(1 + 254 * (d_max - d) / (d_max - d_min) + 0.5); when
    d_max == d_min every valid pixel is 255; with no valid pixel all are 0.
    """
    d = depth_crop.astype(np.float64)
    valid = d > 0.0
    if mask_crop is not None:
        valid &= mask_crop != 0
    out = np.zeros(d.shape, dtype=np.uint8)
    if not valid.any():
        return out
    dv = d[valid]
    dmin = dv.min()
    dmax = dv.max()
    if dmax == dmin:
        out[valid] = 255
        return out
    t = (dmax - dv) / (dmax - dmin)
    out[valid] = np.floor(1.0 + 254.0 * t + 0.5).astype(np.uint8)
    return out


def cell_mask(mask_crop: np.ndarray, cells: int) -> np.ndarray:
    """Feature-cell mask: cell (i, j) is 1 when any pixel of its block is non-zero.

    The crop side must be a multiple of ``cells``.
    """
    n = mask_crop.shape[0]
    if n % cells != 0 or mask_crop.shape[1] != n:
        raise ValueError(f"crop {mask_crop.shape} is not a square multiple of {cells}")
    b = n // cells
    m = (mask_crop != 0).reshape(cells, b, cells, b)
    return m.any(axis=(1, 3)).astype(np.uint8)


def preprocess(rgb, depth, mask, bbox, mode: str, n: int = CROP_SIZE):
    """Crop RGB, depth and mask for one box; returns (rgb u8 nxnx3, depth u8 nxn, mask u8 nxn).

    ``mode``: "template" and "masked" normalise only depth under the mask (mask required),
    "basic" normalises every pixel with depth. The returned mask is 0/1.
    """
    if mode not in DEPTH_MODES:
        raise ValueError(f"unknown depth mode {mode!r}, expected one of {DEPTH_MODES}")
    if rgb.shape[:2] != depth.shape[:2] or (mask is not None and mask.shape[:2] != depth.shape[:2]):
        raise ValueError("rgb, depth and mask sizes differ")
    win = CropWindow.from_bbox(bbox)
    rgb_c = crop_rgb(rgb, win, n)
    depth_c = crop_nearest(depth.astype(np.float32), win, n)
    if mask is None:
        if mode != "basic":
            raise ValueError(f"depth mode {mode!r} needs a mask")
        mask_c = np.zeros((n, n), dtype=np.uint8)
        depth_n = normalise_depth(depth_c, None)
    else:
        mask_c = (crop_nearest(mask, win, n) != 0).astype(np.uint8)
        depth_n = normalise_depth(depth_c, None if mode == "basic" else mask_c)
    return rgb_c, depth_n, mask_c


def bbox_of_mask(mask: np.ndarray):
    """BOP box of the non-zero pixels of a mask (w = x_max - x_min), or None."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


