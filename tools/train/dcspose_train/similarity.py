"""Masked local cosine similarity and the InfoNCE loss (DESIGN.md section 3)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

OCCLUSION_THRESHOLD = 0.2
TEMPERATURE = 0.1


def similarity_matrix(q: torch.Tensor, t: torch.Tensor, t_mask: torch.Tensor, threshold: float | None = None) -> torch.Tensor:
    """S[i, j]: per-cell cosine between query i and template j, summed over template j's
    cell mask and divided by its area.

    q: [B,C,H,W], t: [M,C,H,W], t_mask: [M,H,W] (0/1). With ``threshold`` (test time,
    occlusion-aware), cells with cosine <= threshold count 0. Empty masks give 0.
    """
    qn = F.normalize(q.float(), dim=1, eps=1e-6)
    tn = F.normalize(t.float(), dim=1, eps=1e-6)
    m = t_mask.float()
    area = m.flatten(1).sum(1).clamp_min(1.0)
    if threshold is None:
        s = torch.einsum("bchw,mchw,mhw->bm", qn, tn, m)
    else:
        cos = torch.einsum("bchw,mchw->bmhw", qn, tn)
        cos = torch.where(cos > threshold, cos, torch.zeros_like(cos))
        s = torch.einsum("bmhw,mhw->bm", cos, m)
    return s / area[None, :]


def info_nce(q: torch.Tensor, t: torch.Tensor, t_mask: torch.Tensor, temperature: float = TEMPERATURE) -> torch.Tensor:
    """InfoNCE over the batch: query i's positive is template i, the others negatives."""
    s = similarity_matrix(q, t, t_mask) / temperature
    target = torch.arange(s.shape[0], device=s.device)
    return F.cross_entropy(s, target)
