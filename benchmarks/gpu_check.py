"""GPU check: the CUDA-path render tests and the renderer benchmark on CUDA, in a few minutes.

    python benchmarks/gpu_check.py [--json results/gpu_check.json] [--repeats 15]   # or: make gpu-check

Checks, one summary line each (``PASS/FAIL/SKIP name: detail``):

- ``render-tests-cuda``: ``pytest -m cuda tests/render`` (every render test that takes the
  ``device`` fixture, on CUDA: the torch reference path, against the CPU kernels where a
  test compares them);
- ``nvdiffrast-tests``: the nvdiffrast backend's tests (when ``nvdiffrast`` is importable);
- ``bench-<renderer>``: the 6-view 320x320 forward + backward of the renderer benchmark
  (``renderer.mv6_case`` / ``fwd_bwd``: a closed ~50k-face mesh at the InstantMesh views) on
  CUDA with the ``torch`` renderer (and ``nvdiffrast``), median wall time with the device
  synchronised, and the largest difference of its image from the CPU kernels' one.

Without CUDA it prints one SKIP line and exits 0 (``--device cpu`` runs the same checks on
the CPU, to test the script). Exit status 1 when a check fails.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as the console scripts set it, before torch loads

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent


def report(status: str, name: str, detail: str, results: list) -> None:
    print(f"{status} {name}: {detail}", flush=True)
    results.append({"status": status, "name": name, "detail": detail})


def pytest_check(name: str, args: list[str], results: list, timeout_s: int = 300) -> None:
    """Run pytest in a subprocess; PASS when it passes, SKIP when nothing ran, else FAIL."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args]
    try:
        done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        report("FAIL", name, f"timed out after {timeout_s} s", results)
        return
    lines = [ln for ln in done.stdout.strip().splitlines() if ln.strip()]
    summary = lines[-1] if lines else done.stderr.strip()[-200:]
    if done.returncode == 0:
        report("PASS", name, summary, results)
    elif done.returncode == 5:  # no tests collected
        report("SKIP", name, "no tests selected", results)
    else:
        print(done.stdout[-4000:], done.stderr[-2000:], sep="\n", flush=True)
        report("FAIL", name, summary, results)


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def median_ms(fn, repeats: int, device: torch.device) -> float:
    """Median wall time (ms) of ``fn`` with the device synchronised, after two warm-up calls."""
    fn(), fn()
    synchronize(device)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        synchronize(device)
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def fwd_bwd(mesh, cams, target, renderer) -> None:
    """The benchmark's loss (``renderer.fwd_bwd``: MSE of the RGBA render to a fixed target,
    backward to vertex positions and colours) with ``renderer``."""
    from fancy123.render import render_rgba
    v = mesh.vertices.clone().requires_grad_()
    c = mesh.vertex_colors.clone().requires_grad_()
    img = render_rgba(mesh.with_(vertices=v, vertex_colors=c), cams, renderer=renderer)
    torch.nn.functional.mse_loss(img, target).backward()


def bench_checks(repeats: int, device: torch.device, results: list) -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from renderer import mv6_case

        from fancy123 import paths
        from fancy123.io.mesh import load_gso_object
        from fancy123.render import NvdiffrastRenderer, TorchRenderer, nvdiffrast_available, render_rgba
    except Exception as e:  # a broken import is this check's failure, not the script's
        report("FAIL", "bench", f"cannot import the benchmark: {type(e).__name__}: {e}", results)
        return
    mesh, cams, _ = mv6_case(load_gso_object(paths.EXAMPLE_OBJECT), 50_000, "remeshed")
    with torch.no_grad():
        cpu_img = render_rgba(mesh, cams, renderer=TorchRenderer())
    mesh_c, cams_c = mesh.to(device), cams.to(device)
    renderers = {"torch": TorchRenderer}
    if nvdiffrast_available() and device.type == "cuda":
        renderers["nvdiffrast"] = lambda: NvdiffrastRenderer(device=device)
    else:
        report("SKIP", "bench-nvdiffrast", "nvdiffrast is not importable", results)
    for name, make in renderers.items():
        try:
            r = make()
            with torch.no_grad():
                img = render_rgba(mesh_c, cams_c, renderer=r)
                target = render_rgba(mesh_c.with_(vertex_colors=mesh_c.vertex_colors * 0.8), cams_c, renderer=r)
            diff = (img.cpu() - cpu_img).abs()
            ms = median_ms(lambda: fwd_bwd(mesh_c, cams_c, target, r), repeats, device)
        except Exception as e:
            report("FAIL", f"bench-{name}", f"{type(e).__name__}: {e}", results)
            continue
        # the torch reference equals the CPU kernels to rounding; nvdiffrast differs at edges
        limit = 1e-4 if name == "torch" else None
        ok = limit is None or float(diff.max()) <= limit
        detail = (f"mv6 320x320 fwd+bwd {ms:.1f} ms (median of {repeats}, {mesh.num_faces} faces); "
                  f"image vs CPU kernels: max {float(diff.max()):.2e}, mean {float(diff.mean()):.2e}")
        report("PASS" if ok else "FAIL", f"bench-{name}", detail, results)
        results[-1].update({"mv6_320_fwd_bwd_ms": ms, "max_abs_diff_vs_cpu": float(diff.max())})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--device", default="cuda", help="cpu: the same checks on the CPU (to test this script)")
    args = ap.parse_args()
    device = torch.device(args.device)
    results: list = []
    if device.type == "cuda" and not torch.cuda.is_available():
        report("SKIP", "gpu-check", f"no CUDA device (torch {torch.__version__}, CUDA build {torch.version.cuda})",
               results)
        return 0
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    print(f"gpu-check on {name} (torch {torch.__version__}, CUDA {torch.version.cuda})", flush=True)
    pytest_check(f"render-tests-{device.type}", (["-m", "cuda"] if device.type == "cuda" else []) + ["tests/render"],
                 results)
    from fancy123.render import nvdiffrast_available
    if nvdiffrast_available() and device.type == "cuda":
        pytest_check("nvdiffrast-tests", ["-k", "nvdiffrast", "tests/render"], results)
    else:
        report("SKIP", "nvdiffrast-tests", "nvdiffrast is not importable (or no CUDA)", results)
    bench_checks(args.repeats, device, results)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"device": name, "checks": results}, indent=2))
    return 1 if any(r["status"] == "FAIL" for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
