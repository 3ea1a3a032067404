"""Camera-search accuracy and speed on GSO objects (docs/fidelity.md, "Accuracy on 35 GSO objects").

Runs the simulated backbone at its defaults once per (object, input elevation), then the camera
search with each metric, and prints one JSON line per search (found elevation, confidence, IoU,
seconds, faces). The evaluation gives the same columns per object with
``fancy123-eval enhancers=[camera_search] backbone.input_elevation=E`` (slower: it scores every stage).

    python docs/scripts/camera_search_accuracy.py OBJ1,OBJ2,... -10,0,20,40 lpips_alex,mse ['{"res": 256}']
"""
import json
import os
import sys
import time
from pathlib import Path

import torch

from fancy123.backbones.simulated import simulated_backbone
from fancy123.components import StageContext
from fancy123.conventions import get_convention
from fancy123.enhancers.camera_search.config import CameraSearchConfig
from fancy123.enhancers.camera_search.search import search_camera
from fancy123.render import default_renderer

torch.set_num_threads(1)
objs = sys.argv[1].split(",")
elevations = [float(e) for e in sys.argv[2].split(",")]
metrics = sys.argv[3].split(",")
extra = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
root = Path(os.environ.get("FANCY123_GSO_ROOT", "shared/gso"))
ctx = StageContext(renderer=default_renderer())
conv = get_convention("instantmesh")
for name in objs:
    for el in elevations:
        res = simulated_backbone({"input_elevation": el, "object": str(root / name)}, ctx)
        eye = res.eval_info["input_camera"].centers[0]
        true = float(torch.rad2deg(torch.asin(eye[1] / eye.norm())))
        for m in metrics:
            t = time.time()
            est = search_camera(res.state.mesh, res.state.input_image, conv, CameraSearchConfig(metric=m, **extra),
                                ctx.renderer)
            print(json.dumps({"object": name, "true": round(true, 2), "metric": m, "found": round(est.elevation, 2),
                              "az": round(est.azimuth, 2), "conf": round(est.confidence, 3), "iou": round(est.iou, 3),
                              "s": round(time.time() - t, 2), "faces": res.state.mesh.num_faces, "notes": est.notes}),
                  flush=True)
