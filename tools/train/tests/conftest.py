"""Shared fixtures: the package on sys.path, the tiny generated data set."""

import sys
from pathlib import Path

import pytest
import torch

TRAIN_DIR = Path(__file__).resolve().parents[1]
REPO = TRAIN_DIR.parents[1]
sys.path.insert(0, str(TRAIN_DIR))
# One intra-op thread: the tests are tiny, and on a shared, loaded CPU OpenMP threads
# waiting on each other cost far more than they gain.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory) -> Path:
    """The tiny procedural pair set at 32x32 (2 objects x 36 templates, 48 queries)."""
    from dcspose_train.data import generate_tiny

    return generate_tiny(tmp_path_factory.mktemp("tiny"), crop_size=32, n_queries=48, seed=0)


@pytest.fixture(scope="session")
def golden_dir() -> Path:
    """tests/data/golden at the repository root."""
    return REPO / "tests" / "data" / "golden"
