"""Time the evaluation metrics on CPU (or the device given).

    .venv/bin/python benchmarks/metrics.py --json benchmarks/results/metrics.json

Images are 24 views (the evaluation protocol) made from the bundled object's texture, resized
to each resolution; pred is a blurred copy. Geometry: the bundled object against a squashed
copy, 100k points each. Reports the median of ``--repeats`` runs in milliseconds.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from fancy123.runtime import tune_process  # noqa: E402

tune_process()  # the CLIs' OpenMP wait policy and allocator setting (fancy123/runtime.py), before torch loads

import kornia  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from fancy123 import paths  # noqa: E402
from fancy123.io import load_gso_object  # noqa: E402
from fancy123.metrics.geometry import geometry_metrics  # noqa: E402
from fancy123.metrics.image import psnr, ssim  # noqa: E402
from fancy123.metrics.lpips import get_lpips, lpips_metric  # noqa: E402


def timed(fn, repeats: int) -> float:
    fn()  # warm-up (weight loading, allocator)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, required=True, help="where to write the results")
    ap.add_argument("--views", type=int, default=24)
    ap.add_argument("--sizes", type=int, nargs="+", default=[320, 512])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    dev = torch.device(args.device)

    mesh = load_gso_object(paths.EXAMPLE_OBJECT)
    tex = mesh.texture.float().permute(2, 0, 1)[None]
    res: dict = {"device": str(dev), "torch": torch.__version__, "threads": torch.get_num_threads(),
                 "cpu": platform.processor() or platform.machine(), "views": args.views,
                 "loadavg_1min_at_start": round(os.getloadavg()[0], 2), "ms": {}}
    for size in args.sizes:
        base = F.interpolate(tex, size=(size, size), mode="bilinear", align_corners=False)
        rolls = [torch.roll(base, shifts=(7 * i, 13 * i), dims=(2, 3)) for i in range(args.views)]
        target = torch.cat(rolls).clamp(0, 1).to(dev)
        pred = kornia.filters.gaussian_blur2d(target, (9, 9), (1.5, 1.5))
        target, pred = target.permute(0, 2, 3, 1).contiguous(), pred.permute(0, 2, 3, 1).contiguous()
        ms = res["ms"]
        ms[f"psnr_{size}"] = timed(lambda: psnr(pred, target), args.repeats)
        ms[f"ssim_{size}"] = timed(lambda: ssim(pred, target), args.repeats)
        for net in ("alex", "vgg"):
            get_lpips(net, device=dev)
            ms[f"lpips_{net}_{size}"] = timed(lambda: lpips_metric(pred, target, net), args.repeats)
        print(f"{size}: " + ", ".join(f"{k}={v:.1f}" for k, v in ms.items() if k.endswith(f"_{size}")), flush=True)

    squashed = mesh.with_(vertices=mesh.vertices * torch.tensor([1.0, 0.8, 1.0]))
    res["ms"]["chamfer_fscore_100k"] = timed(lambda: geometry_metrics(squashed, mesh, n=100_000), args.repeats)
    print(f"chamfer+fscore 100k: {res['ms']['chamfer_fscore_100k']:.1f} ms")
    res["ms"] = {k: round(v, 2) for k, v in res["ms"].items()}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
