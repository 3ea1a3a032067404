"""The glibc allocator tuning applied on import (fancy123/_malloc.py)."""
import os
import subprocess
import sys

import pytest

CHECK = ("import resource, numpy as np, fancy123, fancy123._malloc as m\n"
         "np.ones(8 << 20).sum()\n"  # 64 MB, freed
         "f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
         "for _ in range(5): np.ones(8 << 20).sum()\n"
         "print(m._done, (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) // 5)\n")


def _run(env_value):
    env = {k: v for k, v in os.environ.items() if k != "FANCY123_MALLOC_TUNING"}
    if env_value is not None:
        env["FANCY123_MALLOC_TUNING"] = env_value
    out = subprocess.run([sys.executable, "-c", CHECK], env=env, capture_output=True, text=True, check=True)
    done, faults = out.stdout.split()
    return done == "True", int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc (Linux) only")
def test_large_allocations_reuse_pages_unless_opted_out():
    tuned, faults_tuned = _run(None)
    off, faults_off = _run("0")
    assert tuned and not off
    # a fresh 64 MB mmap faults on every page it touches; a reused heap block does not
    assert faults_off >= 8 and faults_tuned * 4 < faults_off, (faults_tuned, faults_off)
