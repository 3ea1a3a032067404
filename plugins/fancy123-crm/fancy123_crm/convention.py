"""CRM's convention (thu-ml/CRM), each fact with the upstream file it was read from.

- Files of ``run.py --outdir DIR`` (thu-ml/CRM@4964e36:run.py): ``preprocessed_image.png``,
  ``pixel_images.png`` and ``xyz_images.png`` (the 6 generated views and their canonical
  coordinate maps, tiles concatenated side by side: 1 row x 6 of 256^2), ``output3d.zip`` (OBJ,
  MTL and a 1024^2 PNG texture, inference.py ``generate3d``).
- Tile order: the sampler's ``camera_views: [1, 2, 3, 4, 5, 0]``
  (CRM@4964e36:configs/nf7_v3_SNR_rd_size_stroke.yaml), data indices of
  ``get_camera_for_index``: 1 = azimuth -90, 2 = elevation -90 (below), 3 = azimuth 180,
  4 = azimuth 90, 5 = elevation 90 (above), 0 = the front (imagedream/camera_utils.py);
  inference.py moves tile 5 (the front) first for the triplane. Angles are in CRM's OpenGL frame:
  camera at (cos e sin a, sin e, cos e cos a), Y up (``create_camera_to_world_matrix``), the
  project frame's own convention. The in-plane rotation of the top and bottom tiles is not
  defined there (the look-at up vector is parallel to the view); here they are the project
  cameras at elevation +-89.9 (image top toward -Z from above): unverified.
- Orthographic, axis-aligned views: they are laid straight into the triplane
  (``get_tri``, util/utils.py), which spans the FlexiCubes grid [-1, 1]^3: extent 1 (derived).
- Background grey 127 (run.py ``preprocess_image(img, ..., 1.0, (127, 127, 127))``); the input
  is rembg'ed, kept at its size (foreground ratio 1.0: ``do_resize_content(image, 1.0)``), padded
  to a square and composited on that grey, RGB.
- Mesh: ``export_mesh_wt_uv`` (CRM@4964e36:model/crm/model.py) writes vertices (x, z, -y) of its
  Blender (Z-up) frame, faces reversed, ``vt`` = (u, 1 - v) with the texture written unflipped:
  a standard textured OBJ. The Blender frame is CRM's OpenGL frame with ``flip_yz``
  (camera_utils.py ``convert_opengl_to_blender``: blender = (x, -z, y) of OpenGL), so the written
  (x, z, -y) is the OpenGL frame again: front (the azimuth-0 camera) at +Z, Y up, right +X.
"""
from __future__ import annotations

from fancy123.conventions import Convention

GREY = 127 / 255
CRM = Convention(
    name="crm", elevations=(0, -89.9, 0, 0, 89.9, 0), azimuths=(-90, 0, 180, 90, 0, 0), distance=2.0,
    fov_y_deg=None, ortho_extent=1.0, view_res=256, background=(GREY,) * 3, grid=(1, 6),
    input_distance=2.0, input_fov_y_deg=None, elevation_absolute=True, azimuth_absolute=True,
    mesh_to_project=((1, 0, 0), (0, 1, 0), (0, 0, 1)), foreground_ratio=1.0,
    notes="pixel_images.png: 1 x 6 tiles of 256^2 [az -90, below, az 180, az 90, above, front], orthographic, "
          "grey 127; output3d.zip OBJ Y up, front +Z")

FILES = {"views": "pixel_images.png", "ccm": "xyz_images.png", "mesh": "output3d.zip",
         "input": "preprocessed_image.png"}
