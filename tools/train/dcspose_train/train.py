"""Training loop: InfoNCE on query/template pairs, per-epoch validation, checkpoints, resume.

CPU and CUDA run the same code; bf16 autocast is optional. Writes to the output folder:
``config.json``, ``log.csv`` (one row per epoch), ``last.pt`` (resumable, also saved every
``checkpoint_steps`` steps) and ``best.pt`` (best validation top-1).
"""

from __future__ import annotations

import contextlib
import csv
import json
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from . import preprocess as pp
from .augment import augment_rgb
from .config import Config
from .data import PairSet, rotation_angle_deg
from .errors import UserError
from .models import build_model
from .similarity import info_nce, similarity_matrix

LOG_FIELDS = ["epoch", "steps", "train_loss", "val_top1", "val_queries", "pairs_per_s", "seconds"]


def pick_device(name: str) -> torch.device:
    """auto: CUDA where available, else CPU."""
    if name == "cuda" and not torch.cuda.is_available():
        raise UserError("device = 'cuda' but no CUDA device is available")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def autocast(device: torch.device, bf16: bool):
    """bf16 autocast context on the device, or a no-op."""
    if not bf16:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def to_tensors(items, device):
    """Stacks (rgb, depth, mask) crops to float tensors [B,3,S,S], [B,1,S,S] and cell masks."""
    rgb = torch.from_numpy(np.stack([i[0] for i in items])).permute(0, 3, 1, 2).float()
    depth = torch.from_numpy(np.stack([i[1] for i in items]))[:, None].float()
    s = items[0][1].shape[0]
    cells = np.stack([pp.cell_mask(i[2], s // pp.FEATURE_STRIDE) for i in items])
    return rgb.to(device), depth.to(device), torch.from_numpy(cells).float().to(device)


class Trainer:
    """Owns model, optimiser and data for one output folder."""

    def __init__(self, cfg: Config, data_dir: Path, out_dir: Path, fresh: bool = False):
        self.cfg = cfg
        self.data = PairSet(data_dir)
        self.train_idx = self.data.split("train")
        self.val_idx = self.data.split("val")
        if len(self.train_idx) < cfg.batch_size:
            raise UserError(f"{data_dir}: {len(self.train_idx)} training queries with a positive template, fewer than batch_size {cfg.batch_size}")
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.device = pick_device(cfg.device)
        torch.manual_seed(cfg.seed)
        self.model = build_model(cfg.model).to(self.device)
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.epoch, self.step, self.best = 0, 0, -1.0
        last = self.out / "last.pt"
        if last.exists() and not fresh:
            self._resume(last)
        elif cfg.init_onnx:
            self._warm_start(Path(cfg.init_onnx))
        (self.out / "config.json").write_text(json.dumps({"config": cfg.to_dict(), "data": str(data_dir), "crop_size": self.data.crop_size}, indent=1))

    def _resume(self, path: Path):
        ck = torch.load(path, map_location=self.device, weights_only=False)
        if ck.get("model_kind") != self.cfg.model:
            raise UserError(f"{path}: checkpoint is for model {ck.get('model_kind')!r}, config says {self.cfg.model!r} (use --fresh)")
        self.model.load_state_dict(ck["model"])
        self.opt.load_state_dict(ck["optimizer"])
        self.epoch, self.step, self.best = ck["epoch"], ck["step"], ck.get("best", -1.0)
        tqdm.write(f"resumed from {path}: epoch {self.epoch}, step {self.step}")

    def _warm_start(self, path: Path):
        """Initialises the model from an FP32 ONNX export, BatchNorm statistics from 16
        training queries and their 16 templates."""
        from .warmstart import load_onnx_weights

        if not path.exists():
            raise UserError(f"init_onnx = {str(path)!r}: no such file")
        d = self.data
        qs = self.train_idx[:16]
        items = [d.load("queries", d.queries[i]) for i in qs] + [d.load("templates", d.templates[d.positive[i]]) for i in qs]
        rgb, depth, _ = to_tensors(items, self.device)
        n = load_onnx_weights(self.model, path, (rgb, depth))
        tqdm.write(f"warm start from {path}: {n} convolutions")

    def save(self, name: str):
        """Writes a checkpoint atomically (tmp file + rename)."""
        ck = {
            "model": self.model.state_dict(),
            "optimizer": self.opt.state_dict(),
            "model_kind": self.cfg.model,
            "crop_size": self.data.crop_size,
            "config": self.cfg.to_dict(),
            "epoch": self.epoch,
            "step": self.step,
            "best": self.best,
        }
        tmp = self.out / f".{name}.tmp"
        torch.save(ck, tmp)
        tmp.replace(self.out / name)

    def _batches(self, epoch: int):
        g = torch.Generator().manual_seed(self.cfg.seed * 1000 + epoch)
        perm = torch.randperm(len(self.train_idx), generator=g).tolist()
        b = self.cfg.batch_size
        batches = [perm[i : i + b] for i in range(0, len(perm) - b + 1, b)]
        if self.cfg.max_steps_per_epoch:
            batches = batches[: self.cfg.max_steps_per_epoch]
        return batches

    def train_step(self, qs: list[int], gen: torch.Generator) -> float:
        """One optimiser step on the queries with indices ``qs`` (into data.queries)."""
        d = self.data
        q_items = [d.load("queries", d.queries[i]) for i in qs]
        t_items = [d.load("templates", d.templates[d.positive[i]]) for i in qs]
        q_rgb, q_depth, _ = to_tensors(q_items, self.device)
        t_rgb, t_depth, t_cells = to_tensors(t_items, self.device)
        if self.cfg.augment:
            q_rgb = augment_rgb(q_rgb, gen)
        self.model.train()
        with autocast(self.device, self.cfg.bf16):
            fq = self.model(q_rgb, q_depth)
            ft = self.model(t_rgb, t_depth)
        loss = info_nce(fq.float(), ft.float(), t_cells, self.cfg.temperature)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return float(loss.detach())

    @torch.no_grad()
    def features(self, kind: str, idx: list[int], batch: int = 32):
        """Features and cell masks of crops ``idx`` of ``kind`` (eval mode)."""
        self.model.eval()
        recs = self.data.templates if kind == "templates" else self.data.queries
        fs, ms = [], []
        for i in range(0, len(idx), batch):
            items = [self.data.load(kind, recs[j]) for j in idx[i : i + batch]]
            rgb, depth, cells = to_tensors(items, self.device)
            with autocast(self.device, self.cfg.bf16):
                fs.append(self.model(rgb, depth).float())
            ms.append(cells)
        return torch.cat(fs), torch.cat(ms)

    def validate(self) -> tuple[float, int]:
        """Top-1 retrieval accuracy on the val split: the best template (among the query
        object's templates) lies within positive_max_deg of the query rotation."""
        if not self.val_idx:
            return float("nan"), 0
        d = self.data
        t_all = list(range(len(d.templates)))
        ft, mt = self.features("templates", t_all)
        fq, _ = self.features("queries", self.val_idx)
        thr = self.cfg.val_threshold if self.cfg.val_threshold >= 0 else None
        s = similarity_matrix(fq, ft, mt, thr).cpu().numpy()
        t_obj = np.array([t.obj_id for t in d.templates])
        t_R = np.stack([t.R for t in d.templates])
        correct = 0
        for row, qi in zip(s, self.val_idx):
            q = d.queries[qi]
            row = np.where(t_obj == q.obj_id, row, -np.inf)
            best = int(np.argmax(row))
            correct += rotation_angle_deg(t_R[best], q.R) <= d.positive_max_deg
        return correct / len(self.val_idx), len(self.val_idx)

    def run(self) -> list[dict]:
        """Trains until cfg.epochs; returns the log rows written this run."""
        log_path = self.out / "log.csv"
        new_log = not log_path.exists()
        rows = []
        gen = torch.Generator().manual_seed(self.cfg.seed + 17)
        with open(log_path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
            if new_log:
                w.writeheader()
            while self.epoch < self.cfg.epochs:
                batches = self._batches(self.epoch)
                start = self.step
                t0 = time.perf_counter()
                losses = []
                bar = tqdm(batches[start:], desc=f"epoch {self.epoch + 1}/{self.cfg.epochs}", initial=start, total=len(batches), leave=False)
                for qs in bar:
                    losses.append(self.train_step([self.train_idx[i] for i in qs], gen))
                    self.step += 1
                    bar.set_postfix(loss=f"{losses[-1]:.3f}")
                    if self.cfg.checkpoint_steps and self.step % self.cfg.checkpoint_steps == 0:
                        self.save("last.pt")
                secs = time.perf_counter() - t0
                top1, nval = self.validate()
                row = {
                    "epoch": self.epoch + 1,
                    "steps": len(losses),
                    "train_loss": f"{np.mean(losses):.5f}" if losses else "nan",
                    "val_top1": f"{top1:.4f}",
                    "val_queries": nval,
                    "pairs_per_s": f"{len(losses) * self.cfg.batch_size / max(secs, 1e-9):.2f}",
                    "seconds": f"{secs:.1f}",
                }
                w.writerow(row)
                f.flush()
                rows.append(row)
                tqdm.write(" ".join(f"{k}={v}" for k, v in row.items()))
                self.epoch += 1
                self.step = 0
                if top1 == top1 and top1 > self.best:
                    self.best = top1
                    self.save("best.pt")
                self.save("last.pt")
        return rows
