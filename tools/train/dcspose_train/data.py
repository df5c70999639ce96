"""Reader of the training-pair format (docs/training.md) and a tiny procedural generator.

Layout of a data folder::

    dataset.json                      format, version, crop_size, query_depth_mode, ...
    templates.json / queries.json     one record per crop
    templates/{rgb,depth,mask}/<file>.png
    queries/{rgb,depth,mask}/<file>.png
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from . import preprocess as pp
from .errors import UserError

FORMAT = "dcspose-pairs"
VERSION = 1
KINDS = ("templates", "queries")


def rotation_angle_deg(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Angle of R1^T R2 in degrees; broadcasts over leading axes of [...,3,3]."""
    tr = np.einsum("...ij,...ij->...", r1, r2)
    c = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(c))


@dataclass
class Record:
    """One template or query crop."""

    id: int
    obj_id: int
    R: np.ndarray
    file: str
    split: str
    extra: dict


def _load_json(path: Path):
    if not path.is_file():
        raise UserError(f"{path}: missing")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise UserError(f"{path}: bad JSON at line {e.lineno}: {e.msg}") from None


def _records(path: Path, kind: str) -> list[Record]:
    raw = _load_json(path)
    if not isinstance(raw, list):
        raise UserError(f"{path}: expected a JSON list of records")
    out = []
    for i, r in enumerate(raw):
        try:
            R = np.asarray(r["R"], dtype=np.float64).reshape(3, 3)
            out.append(
                Record(
                    id=int(r["id"]),
                    obj_id=int(r["obj_id"]),
                    R=R,
                    file=str(r["file"]),
                    split=str(r.get("split", "train")),
                    extra=r,
                )
            )
        except (KeyError, ValueError, TypeError) as e:
            raise UserError(f"{path}: record {i}: bad or missing field ({e})") from None
    return out


class PairSet:
    """A data folder: templates, queries and each query's positive template."""

    def __init__(self, root: Path):
        root = Path(root)
        if not root.is_dir():
            raise UserError(f"{root}: not a folder")
        meta = _load_json(root / "dataset.json")
        if meta.get("format") != FORMAT or meta.get("version") != VERSION:
            raise UserError(f"{root / 'dataset.json'}: not a {FORMAT} v{VERSION} data set")
        self.root = root
        self.meta = meta
        self.crop_size = int(meta["crop_size"])
        self.positive_max_deg = float(meta.get("positive_max_deg", 5.0))
        self.templates = _records(root / "templates.json", "templates")
        self.queries = _records(root / "queries.json", "queries")
        if not self.templates or not self.queries:
            raise UserError(f"{root}: no templates or no queries")
        self.positive = self._positives()

    def _positives(self) -> dict[int, int]:
        """Query index -> index of its nearest-rotation template of the same object,
        for queries whose nearest one lies within positive_max_deg."""
        by_obj: dict[int, list[int]] = {}
        for i, t in enumerate(self.templates):
            by_obj.setdefault(t.obj_id, []).append(i)
        stacks = {o: np.stack([self.templates[i].R for i in idx]) for o, idx in by_obj.items()}
        pos = {}
        for qi, q in enumerate(self.queries):
            idx = by_obj.get(q.obj_id)
            if not idx:
                continue
            ang = rotation_angle_deg(stacks[q.obj_id], q.R[None])
            j = int(np.argmin(ang))
            if ang[j] <= self.positive_max_deg:
                pos[qi] = idx[j]
        return pos

    def split(self, name: str) -> list[int]:
        """Indices of the queries of one split that have a positive."""
        return [i for i, q in enumerate(self.queries) if q.split == name and i in self.positive]

    def load(self, kind: str, rec: Record):
        """(rgb HxWx3 u8, depth HxW u8, mask HxW 0/1 u8) of one crop."""
        base = self.root / kind
        try:
            rgb = np.asarray(Image.open(base / "rgb" / f"{rec.file}.png").convert("RGB"))
            depth = np.asarray(Image.open(base / "depth" / f"{rec.file}.png").convert("L"))
            mpath = base / "mask" / f"{rec.file}.png"
            if mpath.exists():
                mask = (np.asarray(Image.open(mpath).convert("L")) != 0).astype(np.uint8)
            elif kind == "templates":
                raise UserError(f"{mpath}: missing (templates need a mask)")
            else:
                mask = np.zeros(depth.shape, np.uint8)
        except (OSError, ValueError) as e:
            raise UserError(f"{base}: cannot read crop {rec.file}: {e}") from None
        s = self.crop_size
        if rgb.shape != (s, s, 3) or depth.shape != (s, s) or mask.shape != (s, s):
            raise UserError(f"{base}: crop {rec.file} is not {s}x{s}")
        return rgb, depth, mask


# ---------------------------------------------------------------------------------------
# Tiny procedural data set (for tests and smoke runs).


def _rot(tilt_deg: float, inplane_deg: float) -> np.ndarray:
    a, b = math.radians(tilt_deg), math.radians(inplane_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    rz = np.array([[math.cos(b), -math.sin(b), 0], [math.sin(b), math.cos(b), 0], [0, 0, 1]])
    return rz @ rx


def draw_shape(obj_id: int, tilt: float, inplane: float, size: int, rng, clutter: bool):
    """A full frame (rgb, depth mm, mask) of a notched plate tilted by ``tilt`` and rolled by
    ``inplane`` degrees; object ``obj_id`` sets the plate's proportions."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    c = (size - 1) / 2.0 + (rng.uniform(-2, 2, 2) if clutter else 0.0)
    px, py = xx - c[0] if clutter else xx - c, yy - c[1] if clutter else yy - c
    b = math.radians(inplane)
    u = math.cos(b) * px + math.sin(b) * py
    v = -math.sin(b) * px + math.cos(b) * py
    ct = math.cos(math.radians(tilt))
    v = v / max(ct, 0.2)
    a_half = size * (0.30 + 0.04 * obj_id)
    b_half = size * (0.18 + 0.02 * obj_id)
    inside = (np.abs(u) < a_half) & (np.abs(v) < b_half)
    notch = (u > a_half * 0.3) & (v < -b_half * 0.2)
    mask = inside & ~notch
    hole = (u + a_half * 0.4) ** 2 + v**2 < (b_half * 0.35) ** 2
    mask &= ~hole
    st = math.sin(math.radians(tilt))
    depth_obj = 500.0 + 0.8 * v * st * size / 10.0 + 0.05 * u
    if clutter:
        bg = 650.0 + 0.3 * yy + rng.normal(0, 1.0, (size, size))
        depth = np.where(mask, depth_obj + rng.normal(0, 0.5, (size, size)), bg)
        depth[rng.random((size, size)) < 0.03] = 0.0
    else:
        depth = np.where(mask, depth_obj, 0.0)
    shade = 110 + 90 * ct + 0.6 * u
    grey = np.where(mask, shade, 40 + 30 * (((xx // 6) + (yy // 6)) % 2) if clutter else 0)
    if clutter:
        grey = grey + rng.normal(0, 3.0, (size, size))
    grey = np.clip(grey, 0, 255).astype(np.uint8)
    rgb = np.stack([grey, grey, grey], axis=-1)
    return rgb, depth.astype(np.float32), mask.astype(np.uint8) * 255


def _save(root: Path, kind: str, name: str, rgb, depth, mask):
    for sub, arr in (("rgb", rgb), ("depth", depth), ("mask", mask * 255)):
        d = root / kind / sub
        d.mkdir(parents=True, exist_ok=True)
        Image.fromarray(arr).save(d / f"{name}.png")


def generate_tiny(root: Path, crop_size: int = 64, n_objects: int = 2, n_queries: int = 48, seed: int = 0) -> Path:
    """Writes a small data set in the on-disk format: per object 3 tilts x 12 in-plane
    template crops, and queries within 3 degrees of a template with clutter and noise."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    frame = int(crop_size * 1.5)
    tilts = (0.0, 25.0, 50.0)
    inplanes = tuple(float(a) for a in range(0, 360, 30))
    templates, queries = [], []
    for obj in range(1, n_objects + 1):
        for vi, tilt in enumerate(tilts):
            for inp in inplanes:
                rgb, depth, mask = draw_shape(obj, tilt, inp, frame, rng, clutter=False)
                box = pp.bbox_of_mask(mask)
                r, d, m = pp.preprocess(rgb, depth, mask, box, "template", crop_size)
                name = f"{len(templates):06d}"
                _save(root, "templates", name, r, d, m)
                templates.append({"id": len(templates), "obj_id": obj, "view_id": vi, "inplane_deg": inp, "R": _rot(tilt, inp).ravel().tolist(), "file": name})
    for qi in range(n_queries):
        obj = int(rng.integers(1, n_objects + 1))
        tilt = float(rng.choice(tilts) + rng.uniform(-2, 2))
        inp = float(rng.choice(inplanes) + rng.uniform(-2, 2))
        rgb, depth, mask = draw_shape(obj, max(tilt, 0.0), inp, frame, rng, clutter=True)
        box = pp.bbox_of_mask(mask)
        r, d, m = pp.preprocess(rgb, depth, mask, box, "masked", crop_size)
        name = f"{qi:06d}"
        _save(root, "queries", name, r, d, m)
        queries.append({"id": qi, "obj_id": obj, "R": _rot(max(tilt, 0.0), inp).ravel().tolist(), "t": [0.0, 0.0, 500.0], "split": "val" if qi % 4 == 3 else "train", "file": name, "bbox": box})
    (root / "templates.json").write_text(json.dumps(templates))
    (root / "queries.json").write_text(json.dumps(queries))
    meta = {"format": FORMAT, "version": VERSION, "crop_size": crop_size, "query_depth_mode": "masked", "positive_max_deg": 5.0, "generator": "dcspose_train.data.generate_tiny", "seed": seed}
    (root / "dataset.json").write_text(json.dumps(meta, indent=1))
    return root
