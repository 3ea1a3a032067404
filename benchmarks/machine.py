"""What the benchmarks record about the machine a timing was taken on.

On a shared virtual machine the same code runs at very different speeds from one minute to
the next: the hypervisor takes CPU time away (steal, in ``/proc/stat``), and a virtual core
that shares a physical core with another tenant's runs slower without any steal being
counted. ``core_probe`` measures the second: a fixed chain of dependent floating-point
operations (no memory traffic, so nothing our code does can change it), timed on one core
and then on every core at once. On a dedicated machine both stay constant; on a busy host
they rise, and every other timing rises with them.
"""
from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

PROBE_STEPS = 2_000_000  # about 10 ms on one core of the 2-core VM the results came from


def cpu_ticks() -> tuple[int, int]:
    """(steal, total) CPU ticks of the machine so far (Linux ``/proc/stat``; zeros elsewhere):
    on a virtual machine, time stolen by the hypervisor slows every timing."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


def steal_pct(start: tuple[int, int], end: tuple[int, int]) -> float:
    """Per cent of the machine's CPU time stolen between two :func:`cpu_ticks` readings."""
    return 100.0 * (end[0] - start[0]) / max(1, end[1] - start[1])


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


@njit(cache=True)
def _chain(steps: int) -> float:
    """``steps`` dependent multiply-adds (latency bound: one core's speed, nothing else)."""
    x, y = 1.0, 0.5
    for _ in range(steps):
        x = x * 1.0000001 + y
        y = y * 0.9999999 - 1e-9 * x
    return x + y


@njit(parallel=True, cache=True)
def _chains(steps: int, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in prange(n):
        out[i] = _chain(steps)
    return out


def core_probe(repeats: int = 7) -> dict:
    """Median milliseconds of the fixed chain on one core (``one_core_ms``) and on every core
    at once (``all_cores_ms``, wall time of one chain per thread)."""
    threads = numba.get_num_threads()
    _chain(10), _chains(10, threads)  # compile or load from the cache
    one, every = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        _chain(PROBE_STEPS)
        one.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        _chains(PROBE_STEPS, threads)
        every.append((time.perf_counter() - t) * 1e3)
    return {"one_core_ms": statistics.median(one), "all_cores_ms": statistics.median(every), "threads": threads}


def machine_info(steal: float, probes: list[dict]) -> dict:
    """The ``machine`` record of a benchmark's JSON: CPU model, cores, torch threads, load,
    steal over the run and the :func:`core_probe` readings taken during it."""
    import torch
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "threads": torch.get_num_threads(),
            "torch": torch.__version__, "loadavg_1min": os.getloadavg()[0], "steal_pct": steal,
            "core_probe": probes}
