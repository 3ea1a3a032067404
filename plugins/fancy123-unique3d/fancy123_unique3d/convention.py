"""Unique3D's convention (AiuniAI/Unique3D), each fact with the upstream file it was read from.

- No CLI: the Gradio app's ``generate3dv2`` (AiuniAI/Unique3D@a4f4ad2:app/gradio_3dgen.py) runs
  ``run_mvprediction`` -> ``geo_reconstruct`` -> ``save_glb_and_video`` and writes one
  ``generated_<unix time>.glb`` (scripts/utils.py ``save_glb_and_video``).
- Frame: the final colour projection uses pytorch3d ``look_at_view_transform(1.1, 0, azim)`` at
  azim 0, 90, 180, 270 with orthographic cameras over [-1, 1] (scripts/project_mesh.py
  ``get_cameras_list``, called with ``focal=1`` in scripts/multiview_inference.py
  ``geo_reconstruct``), the input (front) image first: pytorch3d's azimuth puts the camera at
  (sin a, 0, cos a) with Y up, so front = +Z, azimuth 90 = +X, the project frame's convention.
- Export: ``generate3dv2`` scales by 1.35 / 2 and negates x and z; ``save_py3dmesh_with_trimesh_fast``
  negates x and z again for a .glb ("rotate 180 along +Y", scripts/utils.py): the file is the
  reconstruction frame scaled by 0.675, no rotation. Faces unchanged.
- Colours: vertex colours converted sRGB -> linear before export (``srgb_to_linear``, the
  standard piecewise curve, scripts/utils.py), stored as 8 bits; a double-sided material
  (``fix_vert_color_glb``). Import converts them back to sRGB.
- MV images (held in memory, never saved): 4 RGB views of 256^2 on white
  (app/custom_models/mvimg_prediction.py ``run_mvprediction``, ``width=256``) in the order of the
  cameras above; 4 normal maps of 512^2 (used by its own refinement).
- Input preprocessing: rembg, composited on white with the alpha kept, cropped to the alpha
  (> 60) bounding box and padded square (scripts/utils.py ``simple_preprocess``): foreground
  ratio 1.0.
"""
from __future__ import annotations

from fancy123.conventions import Convention

EXPORT_SCALE = 1.35 / 2  # gradio_3dgen.py: vertices / 2 * 1.35
# In the GLB's units (the imported mesh keeps them): the views' extent 1 of the reconstruction
# frame times the export scale. Orthographic, so the distance only has to clear the object:
# Unique3D's 1.1 (x 0.675) would put a 0.1 near plane inside it; 2 is used.
DISTANCE = 2.0
UNIQUE3D = Convention(
    name="unique3d", elevations=(0, 0, 0, 0), azimuths=(0, 90, 180, 270), distance=DISTANCE,
    fov_y_deg=None, ortho_extent=EXPORT_SCALE, view_res=256, background=(1.0, 1.0, 1.0), grid=(1, 4),
    input_distance=DISTANCE, input_fov_y_deg=None, elevation_absolute=True, azimuth_absolute=True,
    mesh_to_project=((1, 0, 0), (0, 1, 0), (0, 0, 1)), foreground_ratio=1.0,
    notes="4 RGB 256^2 held in memory (the run mode saves them as the views file), orthographic, front +Z; "
          "one GLB, scale 0.675, linear vertex colours")


def linear_to_srgb(c):
    """Inverse of Unique3D's ``srgb_to_linear`` (scripts/utils.py): the standard sRGB curve.
    Works on numpy arrays and torch tensors in [0, 1]."""
    import torch
    if isinstance(c, torch.Tensor):
        c = c.clamp(0, 1)
        return torch.where(c <= 0.0031308, c * 12.92, 1.055 * c.clamp_min(1e-12) ** (1 / 2.4) - 0.055).clamp(0, 1)
    import numpy as np
    c = np.clip(c, 0, 1)
    return np.clip(np.where(c <= 0.0031308, c * 12.92, 1.055 * np.maximum(c, 1e-12) ** (1 / 2.4) - 0.055), 0, 1)


def srgb_to_linear(c):
    """Unique3D's ``srgb_to_linear`` (scripts/utils.py), for writing files as it does (tests)."""
    import numpy as np
    c = np.asarray(c, dtype=np.float64)
    return np.clip(np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4), 0, 1)
