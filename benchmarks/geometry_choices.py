"""The measurements behind the ``geometry`` enhancer's library choices and its speed.

    python benchmarks/geometry_choices.py [--objects a,b,...] [--json benchmarks/results/geometry_choices.json]

Inputs: the simulated backbone's states at its defaults (~50k faces, InstantMesh's 6 views of
320 px with their normal maps) of GSO objects of ``shared/gso`` (the bundled lion without it).
Per object:

- remeshing at the input's mean edge length, 3 passes: gpytoolbox ``remesh_botsch`` against
  pymeshlab's ``meshing_isotropic_explicit_remeshing`` (seconds, faces, edge-length spread
  std/mean, smallest angle);
- nearest surface points of the remeshed vertices on the input (the colour transfer): libigl's
  AABB against trimesh's ``nearest.on_surface``;
- the optimiser at the default schedule: largesteps (default) against plain Adam on the
  positions at three learning rates; Chamfer distance (20k samples, normalised as
  ``fancy123-eval``) and ``normal_err`` (24 protocol views, 128 px) against the ground truth,
  which only this script reads; wall and CPU seconds of the stage.

The JSON holds the rows and the medians; ``docs/geometry.md`` quotes them.
"""
from __future__ import annotations

from fancy123.runtime import tune_process

tune_process()  # the CLIs' OpenMP wait policy and allocator setting, before torch loads

import argparse
import copy
import dataclasses
import json
import os
import statistics
import time
from pathlib import Path

import igl
import numpy as np
import torch

from fancy123 import paths
from fancy123.backbones.config import SimulatedBackboneConfig
from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.enhancers.geometry import GeometryConfig, geometry_enhancer
from fancy123.eval.protocol import protocol_cameras, render_normal_views
from fancy123.metrics.geometry import geometry_metrics
from fancy123.metrics.normals import normal_error

OBJECTS = ["TWIST_SHAPE", "Cole_Hardware_Mug_Classic_Blue", "3D_Dollhouse_Sink", "HAMMER_PEG"]
OPTIMISERS = {"largesteps (default)": {}, "adam lr 0.001": {"optimizer": "adam", "lr": 0.001},
              "adam lr 0.003": {"optimizer": "adam", "lr": 0.003}, "adam lr 0.01": {"optimizer": "adam", "lr": 0.01}}


def object_dir(name: str) -> Path:
    root = paths.gso_root()
    if root is not None and (root / name).is_dir():
        return root / name
    if name == paths.EXAMPLE_OBJECT.name:
        return paths.EXAMPLE_OBJECT
    raise SystemExit(f"object {name!r} not found under {root} (shared/gso)")


def edge_stats(v: np.ndarray, f: np.ndarray) -> dict:
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 0)
    lengths = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    angles = igl.internal_angles(v, f.astype(np.int64))
    return {"faces": int(f.shape[0]), "edge_cv": float(lengths.std() / lengths.mean()),
            "min_angle_deg": float(np.degrees(angles.min())), "angles_below_20deg": float((angles < np.radians(20)).mean())}


def remeshers(v: np.ndarray, f: np.ndarray) -> dict:
    import gpytoolbox
    import pymeshlab
    import trimesh

    h = float(igl.avg_edge_length(v, f))
    out = {}
    t = time.perf_counter()
    vb, fb = gpytoolbox.remesh_botsch(v, f.astype(np.int32), 3, h, True)
    out["remesh_botsch"] = {"seconds": time.perf_counter() - t, **edge_stats(vb, fb)}
    t = time.perf_counter()
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)))
    ms.meshing_isotropic_explicit_remeshing(iterations=3, targetlen=pymeshlab.PureValue(h))
    m = ms.current_mesh()
    out["pymeshlab_isotropic"] = {"seconds": time.perf_counter() - t,
                                  **edge_stats(m.vertex_matrix(), m.face_matrix())}
    t = time.perf_counter()
    igl.point_mesh_squared_distance(vb, v, f.astype(np.int64))
    out["closest_igl_seconds"] = time.perf_counter() - t
    t = time.perf_counter()
    trimesh.Trimesh(v, f, process=False).nearest.on_surface(vb)
    out["closest_trimesh_seconds"] = time.perf_counter() - t
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", default=",".join(OBJECTS))
    ap.add_argument("--json", type=Path, default=paths.REPO_ROOT / "benchmarks" / "results" / "geometry_choices.json")
    args = ap.parse_args()
    ctx = StageContext(progress=False)
    cams = protocol_cameras("instantmesh", 128)
    rows = []
    load = os.getloadavg()[0]
    for i, name in enumerate(args.objects.split(",")):
        run = simulated_backbone(SimulatedBackboneConfig(object=str(object_dir(name))), ctx)
        state, gt = run.state, run.ground_truth
        gt_normals = render_normal_views(gt, cams)

        def score(mesh):
            g = geometry_metrics(mesh, gt, n=20000)
            return {"cd": g["cd"], "fscore": g["fscore"], "normal_err": normal_error(render_normal_views(mesh, cams),
                                                                                     gt_normals)}
        row = {"object": name, "faces": state.mesh.num_faces, "initial": score(state.mesh),
               "remesh": remeshers(state.mesh.vertices.double().numpy(), state.mesh.faces.numpy())}
        if i == 0:
            geometry_enhancer(copy.deepcopy(state), GeometryConfig(rounds=1, steps=2), ctx)  # warm-up
        for label, over in OPTIMISERS.items():
            cfg = dataclasses.replace(GeometryConfig(), **over)
            t, c = time.perf_counter(), time.process_time()
            out = geometry_enhancer(copy.deepcopy(state), cfg, ctx)
            row[label] = {"seconds": time.perf_counter() - t, "cpu_seconds": time.process_time() - c,
                          **score(out.mesh)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    summary = {"cores": os.cpu_count(), "torch": torch.__version__, "load_average_at_start": load,
               "config": dataclasses.asdict(GeometryConfig())}
    for label in OPTIMISERS:
        for k in ("seconds", "cd", "normal_err"):
            summary[f"median {label} {k}"] = statistics.median(r[label][k] for r in rows)
    summary["median initial cd"] = statistics.median(r["initial"]["cd"] for r in rows)
    summary["median initial normal_err"] = statistics.median(r["initial"]["normal_err"] for r in rows)
    for k in ("remesh_botsch", "pymeshlab_isotropic"):
        summary[f"median {k} seconds"] = statistics.median(r["remesh"][k]["seconds"] for r in rows)
    for k in ("closest_igl_seconds", "closest_trimesh_seconds"):
        summary[f"median {k}"] = statistics.median(r["remesh"][k] for r in rows)
    print(json.dumps(summary))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({**summary, "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
