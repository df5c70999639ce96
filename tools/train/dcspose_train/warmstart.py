"""Warm start from an exported FP32 ONNX extractor (e.g. the shipped models/edge.onnx).

The export folds every BatchNorm into the convolution before it, so the ONNX graph holds
one (weight, bias) per convolution, in forward order, which is also the order of the
torch model's ``nn.Conv2d`` modules. Loading puts the folded weight into the conv and
rebuilds each BatchNorm so that (a) in eval mode the torch model computes exactly the
ONNX function and (b) in training mode, where BatchNorm normalises with batch
statistics, it still computes about the same: the BatchNorm's running statistics and
affine parameters are set from the per-channel mean and variance of the conv outputs on
calibration crops (gamma = sigma, beta = mu + b, running mean mu, running variance
sigma^2 - eps).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from .errors import UserError


def _bn_of(name: str) -> str | None:
    """The BatchNorm module name that follows conv ``name`` in a torchvision ResNet
    trunk, or None (the fusion convs have a bias and no BatchNorm)."""
    if name.endswith(".conv1"):
        return name[: -len("conv1")] + "bn1"
    if name.endswith(".conv2"):
        return name[: -len("conv2")] + "bn2"
    if name.endswith(".downsample.0"):
        return name[: -1] + "1"
    if name.endswith("_trunk.0"):
        return name[: -1] + "1"
    return None


@torch.no_grad()
def load_onnx_weights(model: nn.Module, onnx_path: Path, calib: tuple[torch.Tensor, torch.Tensor]) -> int:
    """Loads the folded weights of ``onnx_path`` into ``model`` (see the module doc);
    ``calib`` is (rgb [N,3,S,S], depth [N,1,S,S]) float crops. Returns the number of
    convolutions loaded. Raises UserError when the graph does not match the model."""
    import onnx
    from onnx import numpy_helper

    g = onnx.load(str(onnx_path)).graph
    inits = {i.name: numpy_helper.to_array(i) for i in g.initializer}
    onnx_convs = [n for n in g.node if n.op_type == "Conv"]
    mods = dict(model.named_modules())
    convs = [(n, m) for n, m in model.named_modules() if isinstance(m, nn.Conv2d)]
    if len(convs) != len(onnx_convs):
        raise UserError(f"{onnx_path}: {len(onnx_convs)} convolutions, the model has {len(convs)}")
    with_bn = []
    for (name, conv), node in zip(convs, onnx_convs):
        w = inits[node.input[1]]
        b = inits[node.input[2]] if len(node.input) > 2 else np.zeros(w.shape[0], np.float32)
        if tuple(w.shape) != tuple(conv.weight.shape):
            raise UserError(f"{onnx_path}: conv {name} has shape {w.shape} there, {tuple(conv.weight.shape)} here")
        conv.weight.copy_(torch.from_numpy(w.copy()))
        bn_name = _bn_of(name)
        if bn_name is None:
            conv.bias.copy_(torch.from_numpy(b.copy()))
            continue
        bn = mods[bn_name]
        bn.weight.fill_(1.0)
        bn.bias.copy_(torch.from_numpy(b.copy()))
        bn.running_mean.zero_()
        bn.running_var.fill_(1.0 - bn.eps)
        with_bn.append((conv, bn, torch.from_numpy(b.copy())))
    # Per-channel statistics of each conv's output on the calibration crops.
    stats: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}

    def hook(i):
        def f(_m, _inp, out):
            o = out.float().transpose(0, 1).reshape(out.shape[1], -1)
            stats[i] = (o.mean(1), o.var(1))

        return f

    handles = [c.register_forward_hook(hook(i)) for i, (c, _, _) in enumerate(with_bn)]
    model.eval()
    model(*calib)
    for h in handles:
        h.remove()
    for i, (_conv, bn, b) in enumerate(with_bn):
        mu, var = stats[i]
        rv = (var - bn.eps).clamp(min=0.0)
        bn.weight.copy_((rv + bn.eps).sqrt())
        bn.bias.copy_(mu + b)
        bn.running_mean.copy_(mu)
        bn.running_var.copy_(rv)
    return len(convs)
