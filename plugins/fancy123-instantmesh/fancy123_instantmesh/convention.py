"""InstantMesh's conventions: the stock ``run.py`` one (kept in the core, the default of the
``mesh`` and ``simulated`` backbones) and the Fancy123 paper pipeline's variant.

Facts, read from the upstream code (repo@commit:path):

- Internal frame Z up; camera positions ``(r cos e cos a, r cos e sin a, r sin e)``, so azimuth 0
  looks from +X and azimuth 90 from +Y; the look-at up vector is +Z (OpenGL camera axes)
  (TencentARC/InstantMesh@3ff94c9:src/utils/camera_util.py, ``spherical_camera_pose`` and
  ``center_looking_at_camera_pose``). The input is azimuth 0 (the MV azimuths are relative to it),
  so the input's right-hand side is internal +Y (camera x axis = up x back = Z x X).
  Project frame (Y up, input on +Z, right on +X) = (y, z, x) of the internal frame.
- MV views: azimuth 30, 90, ..., 330, elevation +20/-10 alternating, radius 4, FOV 30
  (camera_util.py ``get_zero123plus_input_cameras``); a 640 x 960 grid of 3 rows x 2 columns of
  320^2 tiles, row-major, white (InstantMesh@3ff94c9:run.py, the ``rearrange`` of the saved
  Zero123++ image).
- Stock vertex-colour OBJ: ``save_obj`` maps v -> (x, y, -z) and reverses the winding
  (TencentARC/InstantMesh@bbd3937:src/utils/mesh_util.py); so file -> project is (y, -z, x), a
  mirror (the core's ``INSTANTMESH.mesh_to_project``). The first release (3ff94c9) wrote the
  OBJ unchanged.
- Stock ``--export_texmap`` OBJ: ``save_obj_with_mtl`` writes the internal frame unchanged, with
  ``vt`` as xatlas gives them and the texture PNG flipped vertically (mesh_util.py), i.e. a
  standard OBJ in the internal frame: file -> project is (y, z, x), a rotation.
- Fancy123 paper pipeline: ``mesh_gen`` permutes v -> (y, z, x) before ``save_obj(...,
  flip_normal=False)`` (YuQiao0303/Fancy123@3111f3d:src/run/mesh_gen.py, src/utils/mesh_util.py):
  the OBJ is in the project frame already, winding unchanged. Its MV images are the same
  Zero123++ grid; ``<n>_normal.png`` is a second Zero123++ run (normal ControlNet) in the same
  3 x 2 layout, RGB = n / 2 + 1/2 with a near-zero vector as background, and ``<n>_rmbg.png`` /
  ``<n>_normal_rmbg.png`` are matted RGBA copies (Fancy123@3111f3d:src/run/mv_gen.py,
  fancy123/utils/normal_utils.py ``postprocess_normal_zero123pp``).
- Input preprocessing: rembg, then ``resize_foreground(0.85)`` (InstantMesh run.py); the paper
  pipeline saves ``<n>_input.png`` (foreground ratio 1.0) and ``<n>_pipeline_input.png`` (0.85).
"""
from __future__ import annotations

from dataclasses import replace

from fancy123.conventions import INSTANTMESH

# Project frame = (y, z, x) of InstantMesh's internal frame (camera_util.py, see above).
INTERNAL_TO_PROJECT = ((0, 1, 0), (0, 0, 1), (1, 0, 0))
# save_obj (vertex colours): file = (x, y, -z) of the internal frame -> project = (y, -z, x).
STOCK_OBJ_TO_PROJECT = INSTANTMESH.mesh_to_project
# save_obj_with_mtl (--export_texmap): file = the internal frame.
TEXMAP_OBJ_TO_PROJECT = INTERNAL_TO_PROJECT
IDENTITY = ((1, 0, 0), (0, 1, 0), (0, 0, 1))

# The paper pipeline's files: same cameras, grid and background; the OBJ in the project frame.
INSTANTMESH_FANCY123 = replace(
    INSTANTMESH, name="instantmesh_fancy123", mesh_to_project=IDENTITY,
    notes="InstantMesh as the Fancy123 reference code runs it: OBJ permuted to Y up with the input on +Z "
          "(no mirror), MV normal grid <n>_normal.png in the same 3 x 2 layout")

NORMAL_SUFFIX = "_normal"
