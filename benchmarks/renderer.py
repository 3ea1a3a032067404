"""Renderer speed and correctness benchmark (CPU).

    python benchmarks/renderer.py --json benchmarks/results/renderer.json [--object DIR] [--repeats 15]

A GSO object (default: the bundled one) is subdivided to about 100k faces and rendered at
512x512 from one view: ``raster_ms`` (triangle ids + depth: the numba z-buffer kernel, the
image embree computes too), ``rasterize_ms`` (everything ``rasterize`` returns: that plus the
foreground list and the barycentrics' forward values), ``render_ms`` (full RGBA forward incl. interpolate
and antialias), ``backward_ms`` (MSE of the RGBA render to a fixed target image, backward to vertex positions
and colours),
``embree_ms`` (the same id image by trimesh's embreex ray caster, BVH built beforehand; timed
alternately with ``raster_ms`` so the ratio is a same-load one) and
``id_agreement``. ``mv6_320_fwd_bwd_ms`` (and ``_cpu_ms``, the process's CPU time per call):
forward + backward at 6 InstantMesh views of 320x320 on a ~50k-face mesh of the kind the
enhancers render: the object re-meshed closed by marching cubes (as the simulated backbone
does, and as InstantMesh's FlexiCubes output is), vertex colours from its texture.
``mv6_subdivided_fwd_bwd_ms``: the same on the object midpoint-subdivided to ~50k faces
(``subdivide_to``; its partial last round leaves T-junctions, whose unmatched edges all count
as silhouettes, so it blends about four times as many pixel pairs). ``machine``: CPU model,
cores, threads, load and the hypervisor's CPU steal during the run (``/proc/stat``; on a
shared VM it moves every timing). ``textured_24x512_ms``: a no-grad ``render_rgba`` of the
bundled (textured, UV-mapped) object at 24 views of 512x512 in chunks of 8, as the evaluation
renders. Medians over repeats after a warm-up (numba compiled and cached).
"""
from __future__ import annotations

from fancy123.runtime import tune_process

tune_process()  # the CLIs' OpenMP wait policy and allocator setting (fancy123/runtime.py), before torch loads

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from fancy123 import paths
from fancy123.backbones import defects
from fancy123.cameras import Cameras
from fancy123.conventions import get_convention
from fancy123.io.mesh import load_gso_object
from fancy123.render import rasterize, render_rgba, texture
from fancy123.render.cpu.raster import triangle_ids
from fancy123.render.raycast import embree_triangle_ids, id_agreement, pixel_rays
from fancy123.state import Mesh
from ab import cpu_ticks, steal_pct  # benchmarks/ab.py (on the path: this script's folder)


def subdivide_to(mesh: Mesh, target_faces: int) -> Mesh:
    """Midpoint-subdivide (trimesh) until about ``target_faces``; the last round splits only
    the largest faces. Vertex colours are sampled from the texture at the vertex UVs."""
    v = mesh.vertices.double().numpy()
    f = mesh.faces.numpy()
    uv = mesh.uv.double().numpy() if mesh.uv is not None else None
    while len(f) < target_faces:
        need = (target_faces - len(f)) // 3
        idx = None
        if need < len(f):
            area = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
            idx = np.argsort(-area)[:max(need, 1)]
        attrs = {"uv": uv} if uv is not None else None
        out = trimesh.remesh.subdivide(v, f, face_index=idx, vertex_attributes=attrs)
        v, f = out[0], out[1]
        if uv is not None:
            uv = out[2]["uv"]
    verts = torch.tensor(v, dtype=torch.float32)
    faces = torch.tensor(f, dtype=torch.int64)
    if uv is not None and mesh.texture is not None:
        colors = texture(mesh.texture, torch.tensor(uv, dtype=torch.float32)).clamp(0, 1)
    else:
        colors = torch.full_like(verts, 0.7)
    return Mesh(verts, faces, vertex_colors=colors.contiguous())


def remesh_to(mesh: Mesh, target_faces: int, tolerance: float = 0.05) -> Mesh:
    """The surface of ``mesh`` re-meshed closed (winding number + marching cubes, the
    simulated backbone's ``winding_number_remesh``) to between ``target_faces`` and
    ``(1 + tolerance) * target_faces`` faces where the grid allows (the voxel size is rescaled
    up to four times), with vertex colours transferred from ``mesh``'s texture."""
    v_np, f_np = mesh.vertices.double().numpy(), mesh.faces.numpy()
    asked = target_faces
    for _ in range(4):
        verts, faces, _ = defects.winding_number_remesh(v_np, f_np, asked)
        if target_faces <= len(faces) <= (1 + tolerance) * target_faces:
            break
        asked = int(asked * target_faces / len(faces) * (1 + 0.5 * tolerance))
    colors = defects.transfer_colors(mesh, verts).clamp(0, 1)
    return Mesh(torch.from_numpy(verts), torch.from_numpy(faces).long(), vertex_colors=colors.contiguous())


def mv6_case(base: Mesh, faces: int, kind: str = "remeshed") -> tuple[Mesh, Cameras, torch.Tensor]:
    """The 6-view forward + backward case: ``base`` re-meshed closed (``"remeshed"``, the mesh
    of ``mv6_320_fwd_bwd_ms``) or midpoint-subdivided (``"subdivided"``) to about ``faces``
    faces, the InstantMesh views, and the :func:`fwd_bwd_target` for them."""
    if kind not in ("remeshed", "subdivided"):
        raise ValueError(f"kind must be 'remeshed' or 'subdivided', got {kind!r}")
    mesh = remesh_to(base, faces) if kind == "remeshed" else subdivide_to(base, faces)
    cams = get_convention("instantmesh").mv_cameras()
    return mesh, cams, fwd_bwd_target(mesh, cams)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(steal: float) -> dict:
    """The ``machine`` record of the JSON: CPU model, cores, torch threads, load, steal."""
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "threads": torch.get_num_threads(),
            "torch": torch.__version__, "loadavg_1min": os.getloadavg()[0], "steal_pct": steal}


def median_ms(fn, repeats: int) -> float:
    return median_wall_cpu_ms(fn, repeats)[0]


def median_wall_cpu_ms(fn, repeats: int) -> tuple[float, float]:
    """Medians of the wall time and of the process's CPU time (all threads) per call, after
    one warm-up call. CPU time moves much less than wall time with a VM host's load."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c, t = time.process_time(), time.perf_counter()
        fn()
        wall.append((time.perf_counter() - t) * 1e3)
        cpu.append((time.process_time() - c) * 1e3)
    return statistics.median(wall), statistics.median(cpu)


SETTLE_S = 0.2  # pause before each paired call: embree's worker threads spin for a while after
# it returns, and a call started in that window runs on a busy machine (measured: the id
# kernel right after embree takes 23 ms, after a 0.2 s pause 12 ms)


def paired_median_ms(fn_a, fn_b, repeats: int) -> tuple[float, float]:
    """Medians of two functions timed alternately (a, b, a, b, ...), so that both see the same
    machine load: their ratio is meaningful on a shared machine even when absolute times drift.
    Each call starts after a pause of ``SETTLE_S``, so neither is timed against the other's
    still-spinning threads."""
    fn_a(), fn_b()
    ta, tb = [], []
    for _ in range(repeats):
        for fn, out in ((fn_a, ta), (fn_b, tb)):
            time.sleep(SETTLE_S)
            t = time.perf_counter()
            fn()
            out.append((time.perf_counter() - t) * 1e3)
    return statistics.median(ta), statistics.median(tb)


def fwd_bwd(mesh: Mesh, cams: Cameras, target: torch.Tensor):
    """RGBA render and the MSE to a target image (the loss every enhancer optimises),
    backward to vertex positions and colours."""
    v = mesh.vertices.clone().requires_grad_()
    c = mesh.vertex_colors.clone().requires_grad_()
    img = render_rgba(Mesh(v, mesh.faces, vertex_colors=c), cams)
    torch.nn.functional.mse_loss(img, target).backward()


def fwd_bwd_target(mesh: Mesh, cams: Cameras) -> torch.Tensor:
    """A fixed target for :func:`fwd_bwd`: the mesh rendered with its colours darkened."""
    with torch.no_grad():
        return render_rgba(mesh.with_(vertex_colors=mesh.vertex_colors * 0.8), cams)


def benchmark_args(doc: str, faces: int, repeats: int) -> argparse.ArgumentParser:
    """The options the renderer benchmarks share: --json, --object, --faces, --repeats."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--object", type=Path, default=paths.EXAMPLE_OBJECT)
    ap.add_argument("--faces", type=int, default=faces)
    ap.add_argument("--repeats", type=int, default=repeats)
    return ap


def main() -> None:
    ap = benchmark_args(__doc__, faces=100_000, repeats=15)
    ap.add_argument("--res", type=int, default=512)
    args = ap.parse_args()

    ticks0 = cpu_ticks()
    base = load_gso_object(args.object)
    mesh = subdivide_to(base, args.faces)
    cams = Cameras.from_orbit([20.0], [30.0], 4.0, args.res, fov_y_deg=30.0)
    clip = cams.to_clip(mesh.vertices)
    cnp = clip.numpy()
    fnp = mesh.faces.to(torch.int32).numpy()
    h = w = args.res

    mesh50, mv, mv_target = mv6_case(base, args.faces // 2, "remeshed")
    sub50, _, sub_target = mv6_case(base, args.faces // 2, "subdivided")
    # the 6-view calls first, back to back as in an optimisation loop, after a pause that lets
    # the re-meshing's worker threads go idle (embree's, timed below, spin for a while too)
    time.sleep(1.0)
    mv_ms, mv_cpu_ms = median_wall_cpu_ms(lambda: fwd_bwd(mesh50, mv, mv_target), args.repeats)
    sub_ms = median_ms(lambda: fwd_bwd(sub50, mv, sub_target), args.repeats)

    def ids_only():
        return triangle_ids(cnp, fnp, h, w)

    render_ms = median_ms(lambda: render_rgba(mesh, cams), args.repeats)
    target = fwd_bwd_target(mesh, cams)
    fwd_bwd_ms = median_ms(lambda: fwd_bwd(mesh, cams, target), args.repeats)

    from trimesh.ray.ray_pyembree import RayMeshIntersector
    caster = RayMeshIntersector(trimesh.Trimesh(mesh.vertices.double().numpy(), mesh.faces.numpy(), process=False))
    origins, dirs = pixel_rays(cams)
    # interleaved with embree, so the speed-up is a same-load ratio. `raster_ms` is the issue's
    # "triangle ids + depth" (the z-buffer kernel: the same image embree computes);
    # `rasterize_ms` adds what `rasterize` returns besides (foreground list, barycentrics).
    raster_ms, embree_ms = paired_median_ms(ids_only, lambda: caster.intersects_first(origins[0], dirs[0]),
                                            args.repeats)
    rasterize_ms = median_ms(lambda: rasterize(clip, mesh.faces, args.res), args.repeats)
    ref = embree_triangle_ids(mesh.vertices, mesh.faces, cams)
    agreement = id_agreement(rasterize(clip, mesh.faces, args.res).tri_id.numpy(), ref)

    tex_cams = Cameras.from_orbit([20.0] * 12 + [-10.0] * 12, [30.0 * i for i in range(12)] * 2, 4.0, 512,
                                  fov_y_deg=30.0)

    def textured():
        with torch.no_grad():
            for i in range(0, 24, 8):
                render_rgba(base, tex_cams[i:i + 8])

    textured_ms = median_ms(textured, max(3, args.repeats // 5))

    steal = steal_pct(ticks0, cpu_ticks())
    result = {
        "faces": int(mesh.num_faces), "res": args.res,
        "raster_ms": raster_ms, "rasterize_ms": rasterize_ms, "render_ms": render_ms,
        "backward_ms": fwd_bwd_ms - render_ms, "fwd_bwd_ms": fwd_bwd_ms,
        "embree_ms": embree_ms, "speedup_vs_embree": embree_ms / raster_ms, "id_agreement": agreement,
        "mv6_faces": int(mesh50.num_faces), "mv6_mesh": "remeshed (marching cubes, closed)",
        "mv6_320_fwd_bwd_ms": mv_ms, "mv6_320_fwd_bwd_cpu_ms": mv_cpu_ms,
        "mv6_subdivided_faces": int(sub50.num_faces), "mv6_subdivided_fwd_bwd_ms": sub_ms,
        "textured_faces": int(base.num_faces), "textured_24x512_ms": textured_ms,
        "machine": machine_info(steal),
        "object": str(args.object.name),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
