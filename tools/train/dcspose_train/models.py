"""Feature extractors selected by config: `paper`, `edge`, `1ch`, `rgb` (docs/training.md).

Every model takes ``rgb`` [N,3,S,S] and ``depth`` [N,1,S,S], float32 in 0..255 (the u8
crops of docs/preprocessing.md cast to float), and returns ``features`` [N,16,S/8,S/8].
Input scaling (x/255, ImageNet mean/std; depth replicated to 3 channels) is inside the
model, so it is part of the exported ONNX graph. Weights are always initialised from
scratch: nothing is downloaded.
"""

from __future__ import annotations

import torch
from torch import nn
from torchvision.models import resnet18, resnet50

MODELS = ("paper", "edge", "1ch", "rgb")
FEATURE_DIM = 16
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class InputNorm(nn.Module):
    """0..255 -> (x/255 - mean) / std per channel, for [N,3,H,W] input."""

    def __init__(self):
        super().__init__()
        mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1) * 255.0
        std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1) * 255.0
        self.register_buffer("mean", mean)
        self.register_buffer("inv_std", 1.0 / std)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) * self.inv_std


def paper_trunk() -> nn.Module:
    """ResNet-50 without max-pool, layer4 dilated (stride 1): 2048 x S/8 x S/8."""
    r = resnet50(weights=None, replace_stride_with_dilation=[False, False, True])
    return nn.Sequential(r.conv1, r.bn1, r.relu, r.layer1, r.layer2, r.layer3, r.layer4)


def edge_trunk() -> nn.Module:
    """ResNet-18 cut after layer2 (stride 8): 128 x S/8 x S/8."""
    r = resnet18(weights=None)
    return nn.Sequential(r.conv1, r.bn1, r.relu, r.maxpool, r.layer1, r.layer2)


def fusion(c_in: int, hidden: tuple[int, int]) -> nn.Module:
    """Three 1x1 convolutions to FEATURE_DIM channels."""
    h1, h2 = hidden
    return nn.Sequential(
        nn.Conv2d(c_in, h1, 1),
        nn.ReLU(inplace=True),
        nn.Conv2d(h1, h2, 1),
        nn.ReLU(inplace=True),
        nn.Conv2d(h2, FEATURE_DIM, 1),
    )


class Extractor(nn.Module):
    """Dual-channel (or RGB-only) Siamese feature extractor."""

    def __init__(self, kind: str):
        super().__init__()
        if kind not in MODELS:
            raise ValueError(f"unknown model {kind!r}, expected one of {MODELS}")
        self.kind = kind
        self.norm = InputNorm()
        make, c, hidden = (paper_trunk, 2048, (512, 256)) if kind == "paper" else (edge_trunk, 128, (128, 64))
        self.rgb_trunk = make()
        if kind in ("paper", "edge"):
            self.depth_trunk = make()
        else:
            self.depth_trunk = None
        c_in = c if kind == "rgb" else 2 * c
        self.fuse = fusion(c_in, hidden)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        f_rgb = self.rgb_trunk(self.norm(rgb))
        if self.kind == "rgb":
            return self.fuse(f_rgb)
        trunk = self.depth_trunk if self.depth_trunk is not None else self.rgb_trunk
        # Depth is replicated to 3 channels, as the paper's trunks take it (a no-op when
        # the caller already replicated it: export --depth-channels 3).
        f_depth = trunk(self.norm(depth.expand(-1, 3, -1, -1)))
        return self.fuse(torch.cat([f_rgb, f_depth], dim=1))


def build_model(kind: str) -> Extractor:
    """The extractor named by ``kind``, freshly initialised."""
    return Extractor(kind)


def parameter_count(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
