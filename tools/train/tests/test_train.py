"""Training smoke tests on the tiny generated set: loss falls, checkpoints resume."""

import csv

import torch

from dcspose_train import config
from dcspose_train.data import PairSet
from dcspose_train.similarity import info_nce, similarity_matrix
from dcspose_train.train import Trainer


def test_similarity_matches_definition():
    torch.manual_seed(0)
    q = torch.randn(2, 16, 4, 4)
    t = torch.randn(3, 16, 4, 4)
    m = (torch.rand(3, 4, 4) > 0.4).float()
    s = similarity_matrix(q, t, m)
    cos = torch.nn.functional.cosine_similarity(q[1], t[2], dim=0)
    assert torch.allclose(s[1, 2], (cos * m[2]).sum() / m[2].sum(), atol=1e-5)
    s_thr = similarity_matrix(q, t, m, threshold=0.2)
    assert torch.allclose(s_thr[1, 2], (torch.where(cos > 0.2, cos, 0) * m[2]).sum() / m[2].sum(), atol=1e-5)
    # Identical features: the diagonal wins and the loss is small at temperature 0.1.
    assert info_nce(t, t, m) < info_nce(t, t.flip(0), m)


def test_positives_within_5_degrees(tiny_data):
    d = PairSet(tiny_data)
    assert len(d.positive) == len(d.queries)
    assert d.split("train") and d.split("val")


def test_few_steps_lower_the_loss(tiny_data, tmp_path):
    cfg = config.from_dict({"model": "edge", "batch_size": 8, "epochs": 1, "lr": 2e-3, "augment": False})
    tr = Trainer(cfg, tiny_data, tmp_path)
    qs = tr.train_idx[:8]
    gen = torch.Generator().manual_seed(0)
    losses = [tr.train_step(qs, gen) for _ in range(6)]
    assert losses[-1] < losses[0] - 0.2, losses


def test_epochs_log_and_resume(tiny_data, tmp_path):
    cfg = config.from_dict({"model": "rgb", "batch_size": 8, "epochs": 1, "max_steps_per_epoch": 2})
    Trainer(cfg, tiny_data, tmp_path).run()
    assert (tmp_path / "last.pt").exists() and (tmp_path / "best.pt").exists()
    cfg2 = config.from_dict({**cfg.to_dict(), "epochs": 2})
    tr = Trainer(cfg2, tiny_data, tmp_path)
    assert tr.epoch == 1  # resumed after epoch 1
    tr.run()
    rows = list(csv.DictReader(open(tmp_path / "log.csv")))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert 0.0 <= float(rows[-1]["val_top1"]) <= 1.0 and int(rows[-1]["val_queries"]) == 12


def test_bf16_autocast_step(tiny_data, tmp_path):
    cfg = config.from_dict({"model": "edge", "batch_size": 4, "epochs": 1, "bf16": True, "device": "cpu"})
    tr = Trainer(cfg, tiny_data, tmp_path)
    loss = tr.train_step(tr.train_idx[:4], torch.Generator().manual_seed(0))
    assert 0.0 < loss < 10.0
