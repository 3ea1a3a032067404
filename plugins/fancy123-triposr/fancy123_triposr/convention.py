"""TripoSR's convention, in one place: its files, frame, cameras and input preprocessing.

Read from VAST-AI-Research/TripoSR (commits as read_file gave them; paths in that repository):

- Files (VAST-AI-Research/TripoSR@89067b1:run.py, the save calls near its end):
  ``<output-dir>/<i>/input.png`` and ``<output-dir>/<i>/mesh.obj`` (``--model-save-format glb``:
  ``mesh.glb``), vertex colours from the triplane colour field; ``--bake-texture``:
  ``xatlas.export`` writes the OBJ with UVs and no material, and ``texture.png``
  (``--texture-resolution``, default 2048) is saved flipped top-to-bottom, i.e. in the usual image
  orientation for OBJ UVs; ``--render``: 30 NeRF views ``render_NNN.png`` (256^2) at elevation 0 and
  ``render.mp4``. No MV images otherwise.
- input.png (VAST-AI-Research/TripoSR@89067b1:run.py): rembg, then ``resize_foreground(image,
  0.85)`` (square pad so the object spans 0.85 of the side;
  VAST-AI-Research/TripoSR@68ce8c2:tsr/utils.py), composited on 50% grey and saved as RGB (no
  alpha).
- Frame (VAST-AI-Research/TripoSR@68ce8c2:tsr/utils.py ``get_spherical_cameras``): "right hand
  coordinate system, x back, y right, z up"; camera azimuth from +x toward +y, up +z. The azimuth-0
  camera sits on +x: that is the input view (the scene is reconstructed in the input camera's
  frame). The camera basis there is right = lookat x up, so seen from +x the image right is +y and
  the top +z. Project frame (Y up, input view from +Z, image right +X) = (y, z, x) of TripoSR's: a
  rotation (det +1), no winding change.
- Winding (VAST-AI-Research/TripoSR@0120085:tsr/models/isosurface.py): skimage marching cubes on the
  negated density with the triangle corners reordered [1, 0, 2]: faces point outwards as written.
- Extent: marching cubes over [-radius, radius]^3 (VAST-AI-Research/TripoSR@3f54efe:tsr/system.py
  ``extract_mesh``); radius 0.87 in the hub config (not read here: the hub file is not in the code
  index).
- Cameras (VAST-AI-Research/TripoSR@3f54efe:tsr/system.py ``render``): defaults elevation 0,
  distance 1.9, FOV-y 40, 256 x 256; the NeRF renderer composites on white
  (VAST-AI-Research/TripoSR@249e1b0:tsr/models/nerf_renderer.py: ``comp_rgb += 1 - opacity``) and
  returns RGB only.

The views file (``fancy123_views.png`` + ``.json``, :mod:`fancy123.backbones.views_file`) that
this plugin's run mode writes holds ``TSR.render`` views at the cameras below (azimuths
0/90/180/270 from TripoSR's ``linspace(0, 360, n + 1)[:n]`` with n = 4), RGB on white.
Azimuth and elevation carry over unchanged: TripoSR's camera at (cos e cos a, cos e sin a,
sin e) is, in project coordinates (y, z, x), (cos e sin a, sin e, cos e cos a), the project
camera at elevation e, azimuth a.
"""
from __future__ import annotations

from fancy123.conventions import Convention

# TripoSR frame -> project frame: project = (y, z, x) of TripoSR's (see above).
TRIPOSR_TO_PROJECT = ((0, 1, 0), (0, 0, 1), (1, 0, 0))
# VAST-AI-Research/TripoSR@3f54efe:tsr/system.py render() defaults.
RENDER_DISTANCE = 1.9
RENDER_FOV_Y = 40.0
RENDER_RES = 256
# VAST-AI-Research/TripoSR@89067b1:run.py: --foreground-ratio default; input.png background.
FOREGROUND_RATIO = 0.85
INPUT_BACKGROUND = (0.5, 0.5, 0.5)

TRIPOSR = Convention(
    name="triposr", elevations=(0, 0, 0, 0), azimuths=(0, 90, 180, 270), distance=RENDER_DISTANCE,
    fov_y_deg=RENDER_FOV_Y, ortho_extent=None, view_res=RENDER_RES, background=(1.0, 1.0, 1.0), grid=(1, 4),
    input_distance=RENDER_DISTANCE, input_fov_y_deg=RENDER_FOV_Y,
    # Azimuth 0 is the input view (the azimuth-0 render reproduces it). Whether the output's up
    # follows the input camera's tilt is not stated in the code (TSR takes no camera input), so
    # the elevation is treated as absolute: camera search looks for it.
    elevation_absolute=True, azimuth_absolute=False,
    mesh_to_project=TRIPOSR_TO_PROJECT, foreground_ratio=FOREGROUND_RATIO,
    notes="no MV images saved; run mode writes fancy123_views.png: 1 x 4 NeRF renders 256^2 at az 0/90/180/270, "
          "el 0, distance 1.9, FOV-y 40, white; mesh Z up, input view on +X")
