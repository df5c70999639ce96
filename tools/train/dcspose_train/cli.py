"""Command line: train, export, quantize, compare, bench, tiny-data, golden.

Bad input (missing files, empty data folders, bad configs) prints one line
``dcspose_train: error: ...`` to stderr and exits with code 2; no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from .errors import UserError

EXIT_USER = 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m dcspose_train", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    t = sub.add_parser("train", help="train an extractor on a pair folder")
    t.add_argument("--config", type=Path, help="TOML config (default: built-in defaults)")
    t.add_argument("--data", type=Path, required=True, help="training-pair folder (docs/training.md)")
    t.add_argument("--out", type=Path, required=True, help="output folder (checkpoints, log.csv)")
    t.add_argument("--fresh", action="store_true", help="ignore an existing last.pt instead of resuming")

    e = sub.add_parser("export", help="export a checkpoint to ONNX (opset 17, dynamic batch)")
    e.add_argument("--checkpoint", type=Path, required=True)
    e.add_argument("--out", type=Path, required=True)
    e.add_argument("--depth-channels", type=int, default=1, choices=(1, 3), help="depth input [N,1,S,S] (default) or replicated [N,3,S,S]")

    q = sub.add_parser("quantize", help="INT8 static quantisation (QDQ, per-channel)")
    q.add_argument("--model", type=Path, required=True, help="FP32 ONNX model")
    q.add_argument("--calib", type=Path, required=True, help="pair folder whose crops calibrate")
    q.add_argument("--out", type=Path, required=True)
    q.add_argument("--samples", type=int, default=64, help="number of calibration crops")

    c = sub.add_parser("compare", help="compare FP32 and INT8 models on a pair folder")
    c.add_argument("--fp32", type=Path, required=True)
    c.add_argument("--int8", type=Path, required=True)
    c.add_argument("--data", type=Path, required=True)

    b = sub.add_parser("bench", help="FP32 vs INT8 latency (batch 1) and training throughput")
    b.add_argument("--model", default="edge", help="model kind (random weights)")
    b.add_argument("--crop", type=int, default=224)
    b.add_argument("--threads", type=int, default=2)
    b.add_argument("--runs", type=int, default=50, help="latency runs (0: skip the latency table)")
    b.add_argument("--train-steps", type=int, default=0, help="also time this many training steps")
    b.add_argument("--batch", type=int, default=8, help="training batch for --train-steps")
    b.add_argument("--no-bf16", action="store_true", help="train in FP32 instead of bf16 autocast")

    g = sub.add_parser("tiny-data", help="write the tiny procedural pair set")
    g.add_argument("--out", type=Path, required=True)
    g.add_argument("--crop", type=int, default=64)
    g.add_argument("--queries", type=int, default=48)

    gv = sub.add_parser("golden", help="write the preprocessing golden vectors")
    gv.add_argument("--out", type=Path, required=True)
    return p


def _cmd_train(a):
    from . import config
    from .train import Trainer

    cfg = config.load(a.config)
    Trainer(cfg, a.data, a.out, fresh=a.fresh).run()


def _cmd_export(a):
    from .onnx_tools import export_model, load_checkpoint_model

    model, crop = load_checkpoint_model(a.checkpoint)
    export_model(model, a.out, crop, a.depth_channels)
    print(f"wrote {a.out} (crop {crop}, depth channels {a.depth_channels}, opset 17)")


def _cmd_quantize(a):
    from .onnx_tools import quantize

    if not a.calib.is_dir():
        raise UserError(f"{a.calib}: calibration folder missing")
    quantize(a.model, a.calib, a.out, a.samples)
    print(f"wrote {a.out}")


def _cmd_compare(a):
    from .onnx_tools import compare

    r = compare(a.fp32, a.int8, a.data)
    for k, v in r.items():
        print(f"{k:20s} {v:.4f}" if isinstance(v, float) else f"{k:20s} {v}")


def _cmd_bench(a):
    import numpy as np

    from .models import MODELS, build_model, parameter_count
    from .onnx_tools import bench_session, bench_train, export_model, quantize

    if a.model not in MODELS:
        raise UserError(f"--model {a.model!r}: expected one of {', '.join(MODELS)}")
    if a.crop % 8 or a.crop < 32:
        raise UserError(f"--crop {a.crop}: must be a multiple of 8, at least 32")
    import torch

    torch.manual_seed(0)
    model = build_model(a.model).eval()
    rng = np.random.default_rng(0)
    calib = [
        {"rgb": rng.uniform(0, 255, (1, 3, a.crop, a.crop)).astype(np.float32), "depth": rng.uniform(0, 255, (1, 1, a.crop, a.crop)).astype(np.float32)}
        for _ in range(8)
    ]
    if a.runs > 0:
        with tempfile.TemporaryDirectory() as td:
            fp32 = export_model(model, Path(td) / "fp32.onnx", a.crop)
            int8 = quantize(fp32, calib, Path(td) / "int8.onnx")
            rows = [(name, bench_session(p, a.crop, a.threads, a.runs)) for name, p in (("fp32", fp32), ("int8", int8))]
        print(f"model {a.model} ({parameter_count(model) / 1e6:.2f} M params), crop {a.crop}, batch 1, {a.threads} threads, {a.runs} runs, onnxruntime CPU")
        print(f"{'precision':10s} {'median ms':>10s} {'p90 ms':>10s} {'mean ms':>10s}")
        for name, r in rows:
            print(f"{name:10s} {r['median_ms']:10.2f} {r['p90_ms']:10.2f} {r['mean_ms']:10.2f}")
    if a.train_steps:
        wall, cpu = bench_train(a.model, a.crop, a.batch, a.train_steps, not a.no_bf16, a.threads)
        mode = "fp32" if a.no_bf16 else "bf16 autocast"
        print(f"training {a.model} {a.crop}x{a.crop} batch {a.batch} {mode}, {a.threads} threads, {a.train_steps} steps:")
        print(f"  {wall:.2f} pairs/s wall clock, {cpu:.2f} pairs/s per CPU time ({a.threads} cores busy)")


def _cmd_tiny(a):
    from .data import generate_tiny

    generate_tiny(a.out, a.crop, n_queries=a.queries)
    print(f"wrote {a.out}")


def _cmd_golden(a):
    from .golden import generate

    m = generate(a.out)
    print(json.dumps({"cases": [c["name"] for c in m["cases"]]}))


COMMANDS = {
    "train": _cmd_train,
    "export": _cmd_export,
    "quantize": _cmd_quantize,
    "compare": _cmd_compare,
    "bench": _cmd_bench,
    "tiny-data": _cmd_tiny,
    "golden": _cmd_golden,
}


def main(argv: list[str] | None = None) -> int:
    """Runs one command; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        COMMANDS[args.cmd](args)
    except UserError as e:
        print(f"dcspose_train: error: {e}", file=sys.stderr)
        return EXIT_USER
    except KeyboardInterrupt:
        print("dcspose_train: interrupted (train resumes from last.pt)", file=sys.stderr)
        return 130
    return 0
