#!/usr/bin/env python3
"""Make the tiny ONNX fixtures the engine's extractor tests load (tests/data/models/).

Uses only `onnx` and `numpy`. Run from the repository root:

    .venv/bin/python tools/train/make_fixture_onnx.py

Fixtures (all far below 200 KB):
- tiny_extractor.onnx: the extractor contract (docs/engine.md, docs/training.md): inputs
  `rgb` float32 [N,3,224,224] and `depth` float32 [N,1,224,224] (N dynamic), output
  `features` float32 [N,16,28,28]. Graph: AveragePool 8x8 stride 8 on each input ->
  Concat (4 channels) -> 1x1 Conv (16 out, fixed weights and bias) -> `features`.
- tiny_extractor_depth3.onnx: the same with depth replicated to 3 channels, [N,3,224,224].
- tiny_extractor_batch1.onnx: the same graph with the batch dimension fixed to 1.
- tiny_extractor.expected.f32le: the numpy reference output of tiny_extractor.onnx for
  N=2 deterministic inputs (see `fixture_inputs`; the Rust test builds the same inputs),
  raw little-endian float32, shape [2,16,28,28].
- tiny_extractor_depth3.expected.f32le: the same for tiny_extractor_depth3.onnx.
- wrong_input_size.onnx: inputs [N,3,128,128] / [N,1,128,128], output [N,16,16,16]
  (valid on its own; refused when the caller requires 224, e.g. a bank's crop size).
- wrong_depth_channels.onnx: depth [N,2,224,224].
- wrong_output_channels.onnx: output [N,8,28,28].
- wrong_input_name.onnx: inputs named `image` and `depth`.
- wrong_dtype.onnx: input `rgb` is float64 (cast to float32 inside).
- corrupt.onnx: the first 300 bytes of tiny_extractor.onnx (a truncated protobuf).
"""
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OUT = Path(__file__).resolve().parents[2] / "tests" / "data" / "models"


def weights(out_ch: int, in_ch: int):
    """Fixed 1x1 conv weights [out_ch, in_ch, 1, 1] and bias [out_ch]: small exact formula."""
    o = np.arange(out_ch, dtype=np.float32)[:, None]
    i = np.arange(in_ch, dtype=np.float32)[None, :]
    w = np.sin(0.7 * o + 1.3 * i + 0.1).astype(np.float32)
    b = (0.01 * np.arange(out_ch, dtype=np.float32) - 0.05).astype(np.float32)
    return w.reshape(out_ch, in_ch, 1, 1), b


def build(size=224, out_ch=16, batch="N", rgb_name="rgb", rgb_type=TensorProto.FLOAT, depth_ch=1):
    grid = size // 8
    w, b = weights(out_ch, 3 + depth_ch)
    nodes = []
    rgb_src = rgb_name
    if rgb_type != TensorProto.FLOAT:
        nodes.append(helper.make_node("Cast", [rgb_name], ["rgb_f"], to=TensorProto.FLOAT))
        rgb_src = "rgb_f"
    nodes += [
        helper.make_node("AveragePool", [rgb_src], ["rp"], kernel_shape=[8, 8], strides=[8, 8]),
        helper.make_node("AveragePool", ["depth"], ["dp"], kernel_shape=[8, 8], strides=[8, 8]),
        helper.make_node("Concat", ["rp", "dp"], ["cat"], axis=1),
        helper.make_node("Conv", ["cat", "w", "b"], ["features"], kernel_shape=[1, 1]),
    ]
    graph = helper.make_graph(
        nodes,
        "tiny_extractor",
        [
            helper.make_tensor_value_info(rgb_name, rgb_type, [batch, 3, size, size]),
            helper.make_tensor_value_info("depth", TensorProto.FLOAT, [batch, depth_ch, size, size]),
        ],
        [helper.make_tensor_value_info("features", TensorProto.FLOAT, [batch, out_ch, grid, grid])],
        initializer=[numpy_helper.from_array(w, "w"), numpy_helper.from_array(b, "b")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="dcspose-fixture")
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def fixture_inputs(n=2, size=224, depth_ch=1):
    """Deterministic inputs; engine/tests/extractor.rs builds the same values.

    rgb[n,c,y,x]   = ((n*7 + c*3 + y*5 + x*11) % 17) / 17 - 0.5
    depth[n,c,y,x] = ((n*5 + c*2 + y*3 + x*7) % 13) / 13
    """
    n_, c, y, x = np.meshgrid(np.arange(n), np.arange(3), np.arange(size), np.arange(size), indexing="ij")
    rgb = (((n_ * 7 + c * 3 + y * 5 + x * 11) % 17) / 17.0 - 0.5).astype(np.float32)
    n_, c, y, x = np.meshgrid(np.arange(n), np.arange(depth_ch), np.arange(size), np.arange(size), indexing="ij")
    depth = (((n_ * 5 + c * 2 + y * 3 + x * 7) % 13) / 13.0).astype(np.float32)
    return rgb, depth


def reference(rgb, depth, out_ch=16):
    """numpy reference of the tiny graph: 8x8 average pool, concat, 1x1 conv."""
    def pool(a):
        n, c, h, w = a.shape
        return a.reshape(n, c, h // 8, 8, w // 8, 8).mean(axis=(3, 5))

    cat = np.concatenate([pool(rgb), pool(depth)], axis=1)
    w, b = weights(out_ch, cat.shape[1])
    out = np.einsum("oi,nihw->nohw", w[:, :, 0, 0], cat) + b[None, :, None, None]
    return out.astype(np.float32)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    good = build()
    onnx.save(good, OUT / "tiny_extractor.onnx")
    onnx.save(build(batch=1), OUT / "tiny_extractor_batch1.onnx")
    onnx.save(build(size=128), OUT / "wrong_input_size.onnx")
    onnx.save(build(out_ch=8), OUT / "wrong_output_channels.onnx")
    onnx.save(build(rgb_name="image"), OUT / "wrong_input_name.onnx")
    onnx.save(build(rgb_type=TensorProto.DOUBLE), OUT / "wrong_dtype.onnx")
    onnx.save(build(depth_ch=2), OUT / "wrong_depth_channels.onnx")
    onnx.save(build(depth_ch=3), OUT / "tiny_extractor_depth3.onnx")
    data = (OUT / "tiny_extractor.onnx").read_bytes()
    (OUT / "corrupt.onnx").write_bytes(data[:300])
    rgb, depth = fixture_inputs()
    ref = reference(rgb, depth)
    assert ref.shape == (2, 16, 28, 28)
    ref.astype("<f4").tofile(OUT / "tiny_extractor.expected.f32le")
    rgb3, depth3 = fixture_inputs(depth_ch=3)
    ref3 = reference(rgb3, depth3)
    ref3.astype("<f4").tofile(OUT / "tiny_extractor_depth3.expected.f32le")
    try:  # cross-check the reference against onnxruntime when it is installed
        import onnxruntime as ort

        for name, (r, d, want) in {"tiny_extractor": (rgb, depth, ref), "tiny_extractor_depth3": (rgb3, depth3, ref3)}.items():
            sess = ort.InferenceSession(str(OUT / f"{name}.onnx"), providers=["CPUExecutionProvider"])
            got = sess.run(["features"], {"rgb": r, "depth": d})[0]
            print(f"{name}: onnxruntime vs numpy max abs diff:", float(np.abs(got - want).max()))
    except ImportError:
        pass
    for p in sorted(OUT.iterdir()):
        print(f"{p.name}: {p.stat().st_size} bytes")


if __name__ == "__main__":
    main()
