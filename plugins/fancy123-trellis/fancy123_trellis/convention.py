"""TRELLIS's convention, in one place: its files, frame, cameras and input preprocessing.

Read from microsoft/TRELLIS (commits as read_file gave them; paths in that repository):

- Files (microsoft/TRELLIS@2df2c2d:example.py): ``pipeline.run(image, seed=1)`` gives Gaussians, a
  radiance field and a mesh; ``postprocessing_utils.to_glb(gaussian, mesh, simplify=0.95,
  texture_size=1024)`` -> ``sample.glb``; ``gaussian.save_ply("sample.ply")``; videos
  ``sample_gs.mp4``/``sample_rf.mp4``/``sample_mesh.mp4``. Written to the working directory, one
  sample per script run: no MV images, no input picture.
- sample.glb (microsoft/TRELLIS@dd94dd7:trellis/utils/postprocessing_utils.py ``to_glb``): UV
  texture baked from renders of the Gaussians (``texture_size``), 95% of the faces removed by
  default, PBR base colour; vertices ``vertices @ [[1, 0, 0], [0, 0, -1], [0, 1, 0]]`` = (x, z, -y)
  of the model's Z-up frame ("Rotate from z-up to y-up"). The model's frame is the cube [-0.5,
  0.5]^3.
- Frame in the file: Y up (glTF). Project frame = the file's (identity): glTF's front +Z is the
  project's input side. TRELLIS's output is **not posed like the input picture**: its conditioning
  renders used random yaw, pitch and FOV (BACKBONES.md, dataset_toolkits/ render_cond.py), so the
  input camera is unknown (``input_aligned=False``: camera search mode auto searches azimuth,
  elevation and FOV).
- Cameras (microsoft/TRELLIS@06feb3a:trellis/utils/render_utils.py
  ``yaw_pitch_r_fov_to_extrinsics_intrinsics``): a camera at yaw, pitch (radians), distance r sits
  at r (sin yaw cos pitch, cos yaw cos pitch, sin pitch) in the model frame, looks at the origin
  with up +z; FOV in degrees, the same on x and y. ``render_video`` defaults: r 2, FOV 40, 512 x
  512, black background. In file/project coordinates (x, z, -y) that camera is at r (sin yaw cos
  pitch, sin pitch, -cos yaw cos pitch): the project camera at elevation = pitch, azimuth = 180 deg
  - yaw.
- Input (microsoft/TRELLIS@23c4261:trellis/pipelines/trellis_image_to_3d.py ``preprocess_image``):
  rembg (u2net) unless the picture has alpha, square crop of 1.2 x the bounding box of alpha > 0.8
  (foreground ratio 1 / 1.2), resized to 518, RGB premultiplied by alpha (black background).

The views file (``fancy123_views.png`` + ``.json``) this plugin's run mode writes holds renders
of TRELLIS's own Gaussians (``render_utils.render_frames``) at project azimuths 0/90/180/270
(yaw 180/90/0/-90 deg), elevation 0, r 2, FOV 40, on white.
"""
from __future__ import annotations

import math

from fancy123.conventions import Convention

VIEW_DISTANCE = 2.0  # render_utils.render_video default r
VIEW_FOV = 40.0  # render_utils.render_video default fov
VIEW_RES = 512  # render_utils.render_frames default resolution
FOREGROUND_RATIO = 1 / 1.2  # preprocess_image: crop 1.2 x the bounding box
MV_AZIMUTHS = (0, 90, 180, 270)


def trellis_yaw(azimuth_deg: float) -> float:
    """render_utils yaw (radians) of the camera at project azimuth ``azimuth_deg``."""
    return math.radians(180.0 - azimuth_deg)


TRELLIS = Convention(
    name="trellis", elevations=(0, 0, 0, 0), azimuths=MV_AZIMUTHS, distance=VIEW_DISTANCE, fov_y_deg=VIEW_FOV,
    ortho_extent=None, view_res=VIEW_RES, background=(1.0, 1.0, 1.0), grid=(1, 4),
    input_distance=VIEW_DISTANCE, input_fov_y_deg=VIEW_FOV,
    elevation_absolute=True, azimuth_absolute=True,
    mesh_to_project=((1, 0, 0), (0, 1, 0), (0, 0, 1)), foreground_ratio=FOREGROUND_RATIO, input_aligned=False,
    notes="sample.glb Y up in [-0.5, 0.5]^3, not posed like the input (full camera search); no MV images: run "
          "mode writes fancy123_views.png, 1 x 4 Gaussian renders 512^2 at az 0/90/180/270, r 2, FOV 40, white")
