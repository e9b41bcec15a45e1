"""Shared test fixtures."""

import os
from pathlib import Path

import pytest

import robocal  # noqa: F401 - before NumPy and PyTorch load: it pins their kernels (robocal.numerics)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
FULL = os.environ.get("ROBOCAL_FULL") == "1"


def pytest_configure(config):
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


@pytest.fixture
def shared_dir() -> Path:
    """Path to ../shared; skips the test when it is absent."""
    if not SHARED.is_dir():
        pytest.skip("needs ../shared beside the checkout (seed texts and raw RobotCali data)")
    return SHARED
