"""Helpers of scripts/train_edge.sh (the shipped `edge` model).

  split SRC TRAIN VAL [--extra N] [--val-max M]
                                    split a `dcspose train-data` folder into a training
                                    folder (train queries + their templates) and a small
                                    validation folder (M random val queries + their templates + N
                                    distractor templates drawn from the training ones);
                                    both reference SRC's PNGs through symbolic links.
  val --checkpoint CK --data VAL --csv OUT [--threads 2]
                                    top-1 retrieval on VAL (best template among the
                                    query object's templates within 5 degrees), appended
                                    as one row to OUT.
  plot --log LOG --val VALCSV --out PNG

Why: `dcspose_train train` validates against every template of its data folder, which for
thousands of 224x224 crops costs more CPU time per epoch than the training steps on this
2-core machine; the validation folder here holds a few hundred templates instead.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import sys
import time
from pathlib import Path


def split(a):
    src, tr, va = Path(a.src).resolve(), Path(a.train), Path(a.val)
    meta = json.loads((src / "dataset.json").read_text())
    qs = json.loads((src / "queries.json").read_text())
    ts = json.loads((src / "templates.json").read_text())
    by_file = {t["file"]: t for t in ts}
    train_q = [q for q in qs if q.get("split", "train") == "train"]
    val_q = [q for q in qs if q.get("split") == "val"]
    if not train_q or not val_q:
        sys.exit(f"{src}: needs both train and val queries (got {len(train_q)}, {len(val_q)})")
    rng = random.Random(a.seed)
    if a.val_max and len(val_q) > a.val_max:
        val_q = sorted(rng.sample(val_q, a.val_max), key=lambda q: q["id"])
    extra = rng.sample(train_q, min(a.extra, len(train_q)))
    for out, q, t in (
        (tr, train_q, [by_file[x["file"]] for x in train_q]),
        (va, val_q, [by_file[x["file"]] for x in val_q] + [by_file[x["file"]] for x in extra]),
    ):
        out.mkdir(parents=True, exist_ok=True)
        for kind in ("queries", "templates"):
            link = out / kind
            if not link.exists():
                os.symlink(src / kind, link)
        m = dict(meta, split_of=str(src), pairs=len(q), templates=len(t))
        (out / "dataset.json").write_text(json.dumps(m, indent=1))
        (out / "queries.json").write_text(json.dumps(q))
        (out / "templates.json").write_text(json.dumps(t))
        print(f"{out}: {len(q)} queries, {len(t)} templates")


def val(a):
    import numpy as np
    import torch

    from dcspose_train.data import PairSet, rotation_angle_deg
    from dcspose_train.onnx_tools import load_checkpoint_model
    from dcspose_train.similarity import similarity_matrix
    from dcspose_train.train import to_tensors

    torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    ck = torch.load(a.checkpoint, map_location="cpu", weights_only=False)
    model, _ = load_checkpoint_model(Path(a.checkpoint))
    model.eval()
    d = PairSet(Path(a.data))

    @torch.no_grad()
    def feats(kind, recs):
        fs, ms = [], []
        for i in range(0, len(recs), 32):
            items = [d.load(kind, r) for r in recs[i : i + 32]]
            rgb, depth, cells = to_tensors(items, "cpu")
            with torch.autocast("cpu", dtype=torch.bfloat16):
                fs.append(model(rgb, depth).float())
            ms.append(cells)
        return torch.cat(fs), torch.cat(ms)

    ft, mt = feats("templates", d.templates)
    fq, _ = feats("queries", d.queries)
    s = similarity_matrix(fq, ft, mt, 0.2).numpy()
    t_obj = np.array([t.obj_id for t in d.templates])
    q_obj = np.array([q.obj_id for q in d.queries])
    s = np.where(t_obj[None] == q_obj[:, None], s, -np.inf)
    best = s.argmax(1)
    t_R = np.stack([t.R for t in d.templates])
    q_R = np.stack([q.R for q in d.queries])
    ang = rotation_angle_deg(t_R[best], q_R)
    top1 = float((ang <= d.positive_max_deg).mean())
    per_obj = {int(o): float((ang[q_obj == o] <= d.positive_max_deg).mean()) for o in np.unique(q_obj)}
    row = {
        "epoch": ck["epoch"],
        "val_top1": f"{top1:.4f}",
        "val_queries": len(d.queries),
        "val_templates": len(d.templates),
        "median_err_deg": f"{float(np.median(ang)):.2f}",
        "per_object": json.dumps(per_obj),
        "seconds": f"{time.perf_counter() - t0:.1f}",
    }
    out = Path(a.csv)
    new = not out.exists()
    with open(out, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)
    print(" ".join(f"{k}={v}" for k, v in row.items() if k != "per_object"))


def plot(a):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log = list(csv.DictReader(open(a.log)))
    vals = list(csv.DictReader(open(a.val))) if Path(a.val).exists() else []
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot([int(r["epoch"]) for r in log], [float(r["train_loss"]) for r in log], "o-")
    ax[0].set_xlabel("epoch")
    ax[0].set_ylabel("InfoNCE loss (train, mean over epoch)")
    ax[0].grid(alpha=0.3)
    ax[1].plot([int(r["epoch"]) for r in vals], [float(r["val_top1"]) for r in vals], "o-", color="C1")
    ax[1].set_xlabel("epoch")
    ax[1].set_ylabel("val top-1 within 5 deg (seen objects)")
    ax[1].set_ylim(0, 1)
    ax[1].grid(alpha=0.3)
    fig.suptitle(a.title)
    fig.tight_layout()
    fig.savefig(a.out, dpi=100)
    print(f"wrote {a.out}")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("split")
    s.add_argument("src")
    s.add_argument("train")
    s.add_argument("val")
    s.add_argument("--extra", type=int, default=200)
    s.add_argument("--val-max", type=int, default=200, help="at most this many val queries (random)")
    s.add_argument("--seed", type=int, default=0)
    v = sub.add_parser("val")
    v.add_argument("--checkpoint", required=True)
    v.add_argument("--data", required=True)
    v.add_argument("--csv", required=True)
    v.add_argument("--threads", type=int, default=2)
    g = sub.add_parser("plot")
    g.add_argument("--log", required=True)
    g.add_argument("--val", required=True)
    g.add_argument("--out", required=True)
    g.add_argument("--title", default="edge model, CPU training")
    a = p.parse_args()
    {"split": split, "val": val, "plot": plot}[a.cmd](a)


if __name__ == "__main__":
    main()
