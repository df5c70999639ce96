"""Warm start from an ONNX export: the torch model then computes the exported function,
in eval mode exactly and in training mode (batch statistics) nearly."""

import numpy as np
import pytest
import torch

from dcspose_train.errors import UserError
from dcspose_train.models import build_model
from dcspose_train.onnx_tools import export_model
from dcspose_train.warmstart import load_onnx_weights


def _trained_like(kind):
    """A model whose BatchNorms are not the identity (as after training)."""
    torch.manual_seed(3)
    m = build_model(kind)
    for mod in m.modules():
        if isinstance(mod, torch.nn.BatchNorm2d):
            mod.weight.data.uniform_(0.5, 1.5)
            mod.bias.data.uniform_(-0.2, 0.2)
            mod.running_mean.uniform_(-0.1, 0.1)
            mod.running_var.uniform_(0.5, 2.0)
    return m.eval()


def test_warm_start_reproduces_the_export(tmp_path):
    src = _trained_like("edge")
    onnx_path = export_model(src, tmp_path / "m.onnx", 32)
    x = (torch.rand(6, 3, 32, 32) * 255, torch.rand(6, 1, 32, 32) * 255)
    with torch.no_grad():
        want = src(*x).numpy()
    torch.manual_seed(9)
    dst = build_model("edge")
    assert load_onnx_weights(dst, onnx_path, x) == 23
    with torch.no_grad():
        got = dst.eval()(*x).numpy()
        train_mode = dst.train()(*x).numpy()
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)
    cos = (train_mode * want).sum(1) / (np.linalg.norm(train_mode, axis=1) * np.linalg.norm(want, axis=1) + 1e-9)
    assert cos.mean() > 0.99


def test_a_graph_of_another_model_is_refused(tmp_path):
    onnx_path = export_model(_trained_like("rgb"), tmp_path / "rgb.onnx", 32)
    x = (torch.rand(2, 3, 32, 32) * 255, torch.rand(2, 1, 32, 32) * 255)
    with pytest.raises(UserError, match="convolutions"):
        load_onnx_weights(build_model("edge"), onnx_path, x)
