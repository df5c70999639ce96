"""Training configuration: a TOML file with the keys of `Config`, validated (docs/training.md)."""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from .errors import UserError
from .models import MODELS


@dataclass
class Config:
    """Training settings; every key is optional in the file."""

    model: str = "edge"
    batch_size: int = 16
    epochs: int = 10
    lr: float = 1e-3
    weight_decay: float = 1e-4
    temperature: float = 0.1
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda
    bf16: bool = False  # bf16 autocast (CPU or CUDA)
    augment: bool = True
    max_steps_per_epoch: int = 0  # 0: the whole epoch
    checkpoint_steps: int = 200  # also save mid-epoch every this many steps (0: only per epoch)
    val_threshold: float = 0.2  # occlusion threshold for validation retrieval (<0: none)
    init_onnx: str = ""  # warm start from this FP32 ONNX export (warmstart.py; "" = from scratch)

    def validate(self, where: str = "config") -> "Config":
        """Raises UserError naming the bad key."""
        if self.model not in MODELS:
            raise UserError(f"{where}: model = {self.model!r}, expected one of {', '.join(MODELS)}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise UserError(f"{where}: device = {self.device!r}, expected auto, cpu or cuda")
        for k in ("batch_size", "epochs"):
            if getattr(self, k) < 1:
                raise UserError(f"{where}: {k} must be >= 1")
        if self.batch_size < 2:
            raise UserError(f"{where}: batch_size must be >= 2 (InfoNCE needs negatives)")
        if not self.lr > 0 or not self.temperature > 0:
            raise UserError(f"{where}: lr and temperature must be > 0")
        return self

    def to_dict(self) -> dict:
        """Plain dict (for checkpoints and logs)."""
        return asdict(self)


def from_dict(d: dict, where: str = "config") -> Config:
    """A validated Config from a dict; unknown keys and wrong types are errors."""
    known = {f.name: f for f in fields(Config)}
    kw = {}
    for k, v in d.items():
        if k not in known:
            raise UserError(f"{where}: unknown key {k!r}")
        want = type(getattr(Config(), k))
        if want is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, want) or (want is int and isinstance(v, bool)):
            raise UserError(f"{where}: {k} = {v!r} should be {want.__name__}")
        kw[k] = v
    return Config(**kw).validate(where)


def load(path: Path | None) -> Config:
    """Reads a TOML config; None gives the defaults."""
    if path is None:
        return Config().validate()
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: config file missing")
    try:
        d = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"{path}: bad TOML: {e}") from None
    return from_dict(d, str(path))
