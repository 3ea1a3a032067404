import os

# As the console scripts do (fancy123.runtime), before anything imports torch: with the active
# OpenMP wait policy, torch's and numba's idle threads spin against each other on 2 cores.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# numba's kernel cache where the console scripts put it (per user), so in-process tests and the
# CLI runs they start share one cache instead of compiling twice.
from fancy123.runtime import numba_cache_dir  # noqa: E402

numba_cache_dir()

import pytest

from fancy123 import paths


@pytest.fixture(scope="session")
def example_object():
    """The bundled GSO object folder (always present)."""
    return paths.EXAMPLE_OBJECT


@pytest.fixture(scope="session")
def gso_root():
    root = paths.gso_root()
    if root is None or not root.exists():
        pytest.skip("needs the GSO objects: set FANCY123_GSO_ROOT or place shared/gso beside the repo")
    return root


@pytest.fixture(scope="session")
def weights_dir():
    root = paths.weights_dir()
    if root is None or not (root / "lpips_alex.pth").exists():
        pytest.skip("needs the LPIPS weights: set FANCY123_WEIGHTS_DIR or place shared/weights beside the repo")
    return root
