"""Generates the preprocessing golden vectors in tests/data/golden/ (docs/preprocessing.md).

Inputs are synthetic and deterministic (closed-form patterns, no RNG), written as raw
little-endian files with a JSON manifest, so that the Rust test can read them without numpy.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import preprocess as pp

W, H = 64, 48


def synthetic_inputs():
    """A 64x48 RGB image, depth in mm with holes, and an object mask."""
    yy, xx = np.mgrid[0:H, 0:W]
    rgb = np.zeros((H, W, 3), dtype=np.uint8)
    rgb[..., 0] = (xx * 4 + yy) % 256
    rgb[..., 1] = (yy * 5 + 3 * xx) % 256
    rgb[..., 2] = ((xx // 4 + yy // 4) % 2) * 200 + 20
    # A disc-shaped "part" standing on a tilted "table".
    disc = (xx - 30.0) ** 2 + (yy - 22.0) ** 2 <= 14.0**2
    table = 700.0 + 2.5 * yy + 0.25 * xx
    part = 640.0 - 0.02 * ((xx - 30.0) ** 2 + (yy - 22.0) ** 2) + 0.125 * xx
    depth = np.where(disc, part, table).astype(np.float32)
    holes = ((xx * 7 + yy * 13) % 23 == 0) | ((xx >= 50) & (yy < 6))
    depth[holes] = 0.0
    depth[20:23, 26:29] = 0.0  # a hole inside the part
    mask = disc.astype(np.uint8) * 255
    return rgb, depth, mask


CASES = [
    # name, bbox, mode, size
    ("basic32", None, "basic", 32),
    ("masked32", None, "masked", 32),
    ("template32", None, "template", 32),
    ("edge_masked32", [40, 30, 30, 25], "masked", 32),  # box runs off the bottom right
    ("wide_basic24", [2, 10, 50, 12], "basic", 24),  # w > h, off the top
    ("basic224", None, "basic", 224),
]


def generate(out_dir: Path) -> dict:
    """Writes inputs, expected outputs and manifest.json to ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rgb, depth, mask = synthetic_inputs()
    (out_dir / "input_rgb.u8").write_bytes(rgb.tobytes())
    (out_dir / "input_depth.f32").write_bytes(depth.astype("<f4").tobytes())
    (out_dir / "input_mask.u8").write_bytes(mask.tobytes())
    obj_box = pp.bbox_of_mask(mask)
    manifest = {
        "generator": "python -m dcspose_train golden --out tests/data/golden",
        "rule": "docs/preprocessing.md",
        "input": {
            "width": W,
            "height": H,
            "rgb": "input_rgb.u8",
            "depth": "input_depth.f32",
            "mask": "input_mask.u8",
            "layout": "row-major; rgb interleaved HxWx3 u8; depth f32 little-endian mm (0 = none); mask u8 0/255",
        },
        "cases": [],
    }
    for name, bbox, mode, n in CASES:
        box = obj_box if bbox is None else bbox
        r, d, m = pp.preprocess(rgb, depth, mask, box, mode, n)
        cells = n // pp.FEATURE_STRIDE if n % pp.FEATURE_STRIDE == 0 else None
        entry = {
            "name": name,
            "bbox": box,
            "mode": mode,
            "size": n,
            "rgb": f"{name}_rgb.u8",
            "depth": f"{name}_depth.u8",
            "mask": f"{name}_mask.u8",
        }
        (out_dir / entry["rgb"]).write_bytes(r.tobytes())
        (out_dir / entry["depth"]).write_bytes(d.tobytes())
        (out_dir / entry["mask"]).write_bytes(m.tobytes())
        if cells:
            entry["cells"] = cells
            entry["cell_mask"] = f"{name}_cells.u8"
            (out_dir / entry["cell_mask"]).write_bytes(pp.cell_mask(m, cells).tobytes())
        manifest["cases"].append(entry)
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest
