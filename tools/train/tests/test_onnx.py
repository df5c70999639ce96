"""Export and INT8 quantisation of small models; they load in onnxruntime."""

import numpy as np
import onnx
import onnxruntime as ort
import torch

from dcspose_train.cli import main
from dcspose_train.models import build_model, parameter_count
from dcspose_train.onnx_tools import compare, export_model, quantize


def _run(path, n, crop):
    s = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in s.get_inputs()] == ["rgb", "depth"]
    rng = np.random.default_rng(1)
    rgb = rng.uniform(0, 255, (n, 3, crop, crop)).astype(np.float32)
    depth = rng.uniform(0, 255, (n, 1, crop, crop)).astype(np.float32)
    return s.run(["features"], {"rgb": rgb, "depth": depth})[0], (rgb, depth)


def test_edge_export_and_int8_at_224(tmp_path):
    torch.manual_seed(0)
    model = build_model("edge").eval()
    assert 1.3e6 < parameter_count(model) < 1.5e6
    fp32 = export_model(model, tmp_path / "fp32.onnx", 224)
    assert onnx.load(str(fp32)).opset_import[0].version >= 17
    out, (rgb, depth) = _run(fp32, 2, 224)
    assert out.shape == (2, 16, 28, 28)
    with torch.no_grad():
        ref = model(torch.from_numpy(rgb), torch.from_numpy(depth)).numpy()
    np.testing.assert_allclose(out, ref, rtol=1e-3, atol=1e-3)
    rng = np.random.default_rng(0)
    calib = [{"rgb": rng.uniform(0, 255, (1, 3, 224, 224)).astype(np.float32), "depth": rng.uniform(0, 255, (1, 1, 224, 224)).astype(np.float32)} for _ in range(4)]
    int8 = quantize(fp32, calib, tmp_path / "int8.onnx")
    q, _ = _run(int8, 3, 224)
    assert q.shape == (3, 16, 28, 28)
    assert any(n.op_type == "QuantizeLinear" for n in onnx.load(str(int8)).graph.node)


def test_cli_train_export_quantize_compare(tiny_data, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('model = "1ch"\nbatch_size = 8\nepochs = 1\nmax_steps_per_epoch = 1\n')
    assert main(["train", "--config", str(cfg), "--data", str(tiny_data), "--out", str(tmp_path / "run")]) == 0
    assert main(["export", "--checkpoint", str(tmp_path / "run" / "last.pt"), "--out", str(tmp_path / "m.onnx")]) == 0
    assert main(["quantize", "--model", str(tmp_path / "m.onnx"), "--calib", str(tiny_data), "--out", str(tmp_path / "q.onnx"), "--samples", "8"]) == 0
    out, _ = _run(tmp_path / "q.onnx", 1, 32)
    assert out.shape == (1, 16, 4, 4)
    r = compare(tmp_path / "m.onnx", tmp_path / "q.onnx", tiny_data)
    assert r["crops"] == 72 + 48 and r["queries"] == 48
    assert 0.5 < r["cosine_mean"] <= 1.0001 and 0.0 <= r["same_best_template"] <= 1.0
    capsys.readouterr()
    assert main(["compare", "--fp32", str(tmp_path / "m.onnx"), "--int8", str(tmp_path / "q.onnx"), "--data", str(tiny_data)]) == 0
    assert "same_best_template" in capsys.readouterr().out


def test_bench_prints_tables(capsys):
    assert main(["bench", "--model", "rgb", "--crop", "32", "--runs", "2", "--train-steps", "1", "--batch", "2"]) == 0
    out = capsys.readouterr().out
    assert "fp32" in out and "int8" in out and "pairs/s" in out


def test_export_with_replicated_depth(tiny_data, tmp_path):
    torch.manual_seed(0)
    model = build_model("1ch").eval()
    m1 = export_model(model, tmp_path / "d1.onnx", 32)
    m3 = export_model(model, tmp_path / "d3.onnx", 32, depth_channels=3)
    s3 = ort.InferenceSession(str(m3), providers=["CPUExecutionProvider"])
    assert s3.get_inputs()[1].shape == ["N", 3, 32, 32]
    rng = np.random.default_rng(2)
    rgb = rng.uniform(0, 255, (2, 3, 32, 32)).astype(np.float32)
    depth = rng.uniform(0, 255, (2, 1, 32, 32)).astype(np.float32)
    s1 = ort.InferenceSession(str(m1), providers=["CPUExecutionProvider"])
    a = s1.run(["features"], {"rgb": rgb, "depth": depth})[0]
    b = s3.run(["features"], {"rgb": rgb, "depth": np.repeat(depth, 3, axis=1)})[0]
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)
    q = quantize(m3, tiny_data, tmp_path / "q3.onnx", limit=4)
    assert ort.InferenceSession(str(q), providers=["CPUExecutionProvider"]).get_inputs()[1].shape[1] == 3
