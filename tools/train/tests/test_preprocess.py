"""The numpy preprocessing rule against the golden vectors and analytic cases."""

import json

import numpy as np
import pytest

from dcspose_train import preprocess as pp
from dcspose_train.golden import generate, synthetic_inputs


def _read(d, name, dtype, shape):
    return np.frombuffer((d / name).read_bytes(), dtype=dtype).reshape(shape)


def test_matches_golden_vectors(golden_dir):
    m = json.loads((golden_dir / "manifest.json").read_text())
    w, h = m["input"]["width"], m["input"]["height"]
    rgb = _read(golden_dir, m["input"]["rgb"], np.uint8, (h, w, 3))
    depth = _read(golden_dir, m["input"]["depth"], "<f4", (h, w))
    mask = _read(golden_dir, m["input"]["mask"], np.uint8, (h, w))
    assert len(m["cases"]) >= 5
    for c in m["cases"]:
        n = c["size"]
        r, d, mk = pp.preprocess(rgb, depth, mask, c["bbox"], c["mode"], n)
        np.testing.assert_array_equal(d, _read(golden_dir, c["depth"], np.uint8, (n, n)), err_msg=c["name"])
        np.testing.assert_array_equal(mk, _read(golden_dir, c["mask"], np.uint8, (n, n)), err_msg=c["name"])
        diff = np.abs(r.astype(int) - _read(golden_dir, c["rgb"], np.uint8, (n, n, 3)).astype(int))
        assert diff.max() <= 1, c["name"]
        if "cell_mask" in c:
            cells = c["cells"]
            np.testing.assert_array_equal(pp.cell_mask(mk, cells), _read(golden_dir, c["cell_mask"], np.uint8, (cells, cells)))


def test_golden_files_are_reproducible(tmp_path, golden_dir):
    generate(tmp_path)
    for f in sorted(golden_dir.iterdir()):
        assert (tmp_path / f.name).read_bytes() == f.read_bytes(), f.name


def test_identity_crop_and_zero_fill():
    rgb = np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3)
    win = pp.CropWindow.from_bbox([0, 0, 3, 3])
    assert (win.left, win.top, win.side) == (-0.5, -0.5, 4.0)
    np.testing.assert_array_equal(pp.crop_rgb(rgb, win, 4), rgb)
    shifted = pp.CropWindow(-2.5, -0.5, 4.0)
    out = pp.crop_nearest(rgb[..., 0], shifted, 4)
    assert (out[:, :2] == 0).all() and (out[:, 2:] == rgb[:, :2, 0]).all()


def test_depth_normalisation_rule():
    d = np.array([[0.0, 500.0], [600.0, 550.0]], dtype=np.float32)
    np.testing.assert_array_equal(pp.normalise_depth(d, None), [[0, 255], [1, 128]])
    np.testing.assert_array_equal(pp.normalise_depth(d, np.array([[1, 0], [0, 1]])), [[0, 0], [0, 255]])
    np.testing.assert_array_equal(pp.normalise_depth(d, np.zeros((2, 2))), np.zeros((2, 2)))


def test_masked_mode_ignores_background_depth():
    rgb, depth, mask = synthetic_inputs()
    box = pp.bbox_of_mask(mask)
    _, d_masked, m = pp.preprocess(rgb, depth, mask, box, "masked", 32)
    _, d_basic, _ = pp.preprocess(rgb, depth, mask, box, "basic", 32)
    assert (d_masked[m == 0] == 0).all()
    assert (d_basic[m == 0] > 0).any()
    # The part is nearer than the table, so in basic mode its pixels are bright.
    assert d_basic[(m == 1) & (d_basic > 0)].min() > 128


def test_bad_inputs():
    rgb, depth, mask = synthetic_inputs()
    with pytest.raises(ValueError, match="needs a mask"):
        pp.preprocess(rgb, depth, None, [1, 1, 5, 5], "masked", 8)
    with pytest.raises(ValueError, match="negative"):
        pp.CropWindow.from_bbox([0, 0, -1, 4])
    with pytest.raises(ValueError, match="unknown depth mode"):
        pp.preprocess(rgb, depth, mask, [1, 1, 5, 5], "nope", 8)
