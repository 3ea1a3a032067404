"""The ``device`` fixture: render tests that take it run on the CPU and, where CUDA is
available, again on CUDA (marked ``cuda``: ``pytest -m cuda tests/render`` runs only those;
``benchmarks/gpu_check.py`` does)."""
import pytest
import torch

CUDA = pytest.param("cuda", marks=[pytest.mark.cuda,
                                   pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")])


def pytest_configure(config):
    config.addinivalue_line("markers", "cuda: the CUDA run of a render test (skipped without a GPU)")


@pytest.fixture(params=["cpu", CUDA])
def device(request) -> torch.device:
    return torch.device(request.param)
