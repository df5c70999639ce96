"""ONNX export, INT8 static quantisation, FP32/INT8 comparison and a latency bench.

Exported graph (docs/training.md): inputs ``rgb`` float32 [N,3,S,S] and ``depth`` float32
[N,1,S,S], both 0..255; output ``features`` float32 [N,16,S/8,S/8] (raw, not normalised);
opset 17, dynamic batch N.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from .errors import UserError

OPSET = 17
INPUTS = ("rgb", "depth")
OUTPUT = "features"


def load_checkpoint_model(path: Path):
    """(model in eval mode, crop size) from a training checkpoint."""
    import torch

    from .models import build_model

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: checkpoint missing")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
        model = build_model(ck["model_kind"])
        model.load_state_dict(ck["model"])
    except UserError:
        raise
    except Exception as e:  # noqa: BLE001 - any unreadable checkpoint is a user error
        raise UserError(f"{path}: not a dcspose_train checkpoint ({type(e).__name__}: {e})") from None
    return model.eval(), int(ck.get("crop_size", 224))


def export_model(model, out: Path, crop_size: int, depth_channels: int = 1) -> Path:
    """Exports ``model`` to ONNX with a dynamic batch axis; ``depth_channels`` 3 makes the
    graph take depth already replicated to 3 channels ([N,3,S,S]) instead of [N,1,S,S]."""
    if depth_channels not in (1, 3):
        raise UserError(f"depth channels {depth_channels}: expected 1 or 3")
    import torch

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rgb = torch.zeros(1, 3, crop_size, crop_size)
    depth = torch.zeros(1, depth_channels, crop_size, crop_size)
    model = model.eval()
    dyn = {"rgb": {0: "N"}, "depth": {0: "N"}, OUTPUT: {0: "N"}}
    torch.onnx.export(
        model,
        (rgb, depth),
        str(out),
        input_names=list(INPUTS),
        output_names=[OUTPUT],
        dynamic_axes=dyn,
        opset_version=OPSET,
        dynamo=False,
    )
    _keep_inputs(out, crop_size, depth_channels)
    return out


def _keep_inputs(path: Path, crop_size: int, depth_channels: int):
    """Re-adds a graph input the exporter dropped as unused (``depth`` of the ``rgb``
    model), so that every model has the same interface."""
    import onnx
    from onnx import TensorProto, helper

    m = onnx.load(str(path))
    have = [i.name for i in m.graph.input]
    if "depth" in have:
        return
    m.graph.input.append(helper.make_tensor_value_info("depth", TensorProto.FLOAT, ["N", depth_channels, crop_size, crop_size]))
    onnx.save(m, str(path))


def _session(path: Path, threads: int = 2):
    import onnxruntime as ort

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: model file missing")
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    try:
        return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    except Exception as e:  # noqa: BLE001
        raise UserError(f"{path}: onnxruntime cannot load it ({e})".splitlines()[0]) from None


def _crop_size(sess) -> int:
    s = sess.get_inputs()[0].shape[-1]
    if not isinstance(s, int):
        raise UserError("model input has no fixed crop size")
    return s


def depth_channels(sess) -> int:
    """Channels of the model's ``depth`` input (1, or 3 for replicated depth)."""
    for i in sess.get_inputs():
        if i.name == "depth":
            return int(i.shape[1]) if isinstance(i.shape[1], int) else 1
    raise UserError("model has no input named 'depth'")


def depth_input(depth: np.ndarray, channels: int) -> np.ndarray:
    """A u8 S x S depth crop as the model's [1,C,S,S] float32 input."""
    return np.repeat(depth[None, None].astype(np.float32), channels, axis=1)


def calib_samples(data_dir: Path, crop_size: int, limit: int, channels: int = 1):
    """Up to ``limit`` (rgb, depth) input pairs, alternating templates and queries."""
    from .data import PairSet

    d = PairSet(data_dir)
    if d.crop_size != crop_size:
        raise UserError(f"{data_dir}: crops are {d.crop_size}, model wants {crop_size}")
    recs = []
    for i in range(max(len(d.templates), len(d.queries))):
        for kind, lst in (("templates", d.templates), ("queries", d.queries)):
            if i < len(lst):
                recs.append((kind, lst[i]))
    step = max(1, len(recs) // limit)
    out = []
    for kind, r in recs[::step][:limit]:
        rgb, depth, _ = d.load(kind, r)
        out.append({"rgb": rgb.transpose(2, 0, 1)[None].astype(np.float32), "depth": depth_input(depth, channels)})
    return out


def quantize(model: Path, calib: Path | list, out: Path, limit: int = 64) -> Path:
    """QDQ, per-channel INT8 (U8 activations, S8 weights), MinMax-calibrated."""
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    sess = _session(model)
    n = _crop_size(sess)
    samples = calib if isinstance(calib, list) else calib_samples(Path(calib), n, limit, depth_channels(sess))
    if not samples:
        raise UserError(f"{calib}: no calibration crops")

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.it = iter(samples)

        def get_next(self):
            return next(self.it, None)

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as td:
        pre = Path(td) / "pre.onnx"
        quant_pre_process(str(model), str(pre), skip_symbolic_shape=True)
        quantize_static(
            str(pre),
            str(out),
            Reader(),
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
        )
    return out


def run_model(sess, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Features for a batch."""
    return sess.run([OUTPUT], {"rgb": rgb, "depth": depth})[0]


def compare(fp32: Path, int8: Path, data_dir: Path, threshold: float = 0.2) -> dict:
    """Cosine between FP32 and INT8 outputs per crop, and how often both pick the same best
    template (and a template within positive_max_deg) for each query."""
    import torch

    from . import preprocess as pp
    from .data import PairSet, rotation_angle_deg
    from .similarity import similarity_matrix

    s32, s8 = _session(fp32), _session(int8)
    d = PairSet(data_dir)
    n = _crop_size(s32)
    if d.crop_size != n:
        raise UserError(f"{data_dir}: crops are {d.crop_size}, model wants {n}")

    def feats(sess, kind, recs):
        fs, ms = [], []
        ch = depth_channels(sess)
        for r in recs:
            rgb, depth, mask = d.load(kind, r)
            fs.append(run_model(sess, rgb.transpose(2, 0, 1)[None].astype(np.float32), depth_input(depth, ch))[0])
            ms.append(pp.cell_mask(mask, n // pp.FEATURE_STRIDE))
        return np.stack(fs), np.stack(ms)

    res = {}
    cos = []
    picks = {}
    for name, sess in (("fp32", s32), ("int8", s8)):
        ft, mt = feats(sess, "templates", d.templates)
        fq, _ = feats(sess, "queries", d.queries)
        picks[name] = (ft, fq)
        s = similarity_matrix(torch.from_numpy(fq), torch.from_numpy(ft), torch.from_numpy(mt).float(), threshold).numpy()
        t_obj = np.array([t.obj_id for t in d.templates])
        q_obj = np.array([q.obj_id for q in d.queries])
        s = np.where(t_obj[None] == q_obj[:, None], s, -np.inf)
        picks[name] = picks[name] + (s.argmax(1),)
    for (a, b) in ((picks["fp32"][0], picks["int8"][0]), (picks["fp32"][1], picks["int8"][1])):
        fa, fb = a.reshape(len(a), -1), b.reshape(len(b), -1)
        cos.append((fa * fb).sum(1) / (np.linalg.norm(fa, axis=1) * np.linalg.norm(fb, axis=1) + 1e-12))
    cos = np.concatenate(cos)
    t_R = np.stack([t.R for t in d.templates])
    q_R = np.stack([q.R for q in d.queries])
    res["crops"] = len(cos)
    res["cosine_mean"] = float(cos.mean())
    res["cosine_min"] = float(cos.min())
    res["queries"] = len(d.queries)
    res["same_best_template"] = float((picks["fp32"][2] == picks["int8"][2]).mean())
    for name in ("fp32", "int8"):
        ang = rotation_angle_deg(t_R[picks[name][2]], q_R)
        res[f"top1_{name}"] = float((ang <= d.positive_max_deg).mean())
    return res


def bench_session(path: Path, crop: int, threads: int, runs: int, warmup: int = 5) -> dict:
    """Latency of batch 1 (median, p90, mean in ms)."""
    sess = _session(path, threads)
    rng = np.random.default_rng(0)
    rgb = rng.uniform(0, 255, (1, 3, crop, crop)).astype(np.float32)
    depth = rng.uniform(0, 255, (1, 1, crop, crop)).astype(np.float32)
    for _ in range(warmup):
        run_model(sess, rgb, depth)
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        run_model(sess, rgb, depth)
        ts.append((time.perf_counter() - t0) * 1e3)
    ts = np.array(ts)
    return {"median_ms": float(np.median(ts)), "p90_ms": float(np.percentile(ts, 90)), "mean_ms": float(ts.mean())}


def bench_train(kind: str, crop: int, batch: int, steps: int, bf16: bool, threads: int) -> tuple[float, float]:
    """Training throughput on random crops, CPU: (pairs per wall-clock second, pairs per
    second of this process's CPU time divided by ``threads``). The second figure is what
    the wall-clock rate would be with ``threads`` idle cores, on a shared machine."""
    import torch

    from . import preprocess as pp
    from .models import build_model
    from .similarity import info_nce

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = build_model(kind).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    cells = crop // pp.FEATURE_STRIDE
    x = lambda c: torch.rand(batch, c, crop, crop) * 255.0  # noqa: E731
    mask = torch.ones(batch, cells, cells)
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else torch.autocast("cpu", enabled=False)

    def step():
        with ctx:
            fq = model(x(3), x(1))
            ft = model(x(3), x(1))
        loss = info_nce(fq.float(), ft.float(), mask)
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()  # warm-up
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        step()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return steps * batch / wall, steps * batch / (cpu / threads)
