"""Hunyuan3D-2's convention, in one place: its files, frame, cameras and input preprocessing.

Read from Tencent/Hunyuan3D-2 (commits as read_file gave them; paths in that repository):

- Files: Tencent/Hunyuan3D-2@2958129:minimal_demo.py writes ``mesh.glb`` (the shape:
  ``Hunyuan3DDiTFlowMatchingPipeline`` then ``FloaterRemover``, ``DegenerateFaceRemover``,
  ``FaceReducer``; no colour) and ``texture.glb`` (``Hunyuan3DPaintPipeline(mesh, image)``); the
  Gradio app names them ``white_mesh.glb`` and ``textured_mesh.glb``. The multiview images of the
  paint stage stay in memory; nothing else is saved.
- Shape frame: marching cubes in the box [-1.01, 1.01]^3, faces reversed by ``export_to_trimesh``
  (Tencent/Hunyuan3D-2@4643e9f:hy3dgen/shapegen/pipelines.py: ``mesh_f[:, ::-1]``) so they point
  outwards; Y up (glTF).
- Paint frame (Tencent/Hunyuan3D-2@7e7353f:hy3dgen/texgen/differentiable_renderer/mesh_render.py,
  ``load_mesh``/``set_mesh``): the mesh is mapped (x, y, z) -> (-x, z, -y) into the renderer's Z-up
  frame, its bounding-box centre moved to the origin and scaled so that twice its largest distance
  from the centre is ``scale_factor`` 1.15 (bounding radius 0.575). The textured mesh is written
  back from that frame (``get_mesh``: the axis map undone, the normalisation kept), so texture.glb
  is centred with bounding radius 0.575 while mesh.glb keeps the shape's scale.
- Paint cameras (Tencent/Hunyuan3D-2@2958129:hy3dgen/texgen/pipelines.py ``Hunyuan3DTexGenConfig``):
  azimuths [0, 90, 180, 270, 0, 180], elevations [0, 0, 0, 0, 90, -90], view weights [1, 0.1, 0.5,
  0.1, 0.05, 0.05]; orthographic, ``ortho_scale`` 1.2 (the view spans [-0.6, 0.6], mesh_render.py
  ``get_orthographic_projection_matrix(left=-ortho_scale * 0.5, ...)``), camera distance 1.45.
  Tencent/Hunyuan3D-2@7e7353f:hy3dgen/texgen/differentiable_renderer/camera_utils.py
  ``get_mv_matrix``: elev -> -elev, azim -> azim + 90, position (cos e cos a, cos e sin a, sin e) in
  the renderer frame, up +z. Azimuth 0 is then the renderer's +y, i.e. the file's +Z; azimuth 90 the
  renderer's -x, i.e. the file's +X; the renderer's rasteriser puts NDC y = -1 in image row 0 (as
  a re-implementation of custom_rasterizer states; its CUDA source not read), so the file's +Y is
  up in the images. The input picture is the reference of the azimuth-0 view
  (weight 1): the front is +Z. Project frame = the file's (identity); Hunyuan azimuth/elevation =
  project azimuth/elevation.
- Input (Tencent/Hunyuan3D-2@7e7353f:hy3dgen/shapegen/preprocessors.py ``ImageProcessorV2``):
  recentred so the object spans 1 - border_ratio = 0.85 of the side (border_ratio 0.15), on white,
  512^2; the paint stage recentres with border 0.2 (texgen/pipelines.py ``recenter_image``).

The import mode normalises the mesh as the paint renderer does (so texture.glb stays as it is and
mesh.glb gets the paint stage's scale) and records the inverse in ``State.backbone_frame``.
The views file its run mode writes holds the paint stage's four elevation-0 multiview images
(captured from ``bake_from_multiview``), orthographic extent 0.6 at distance 1.45 in that frame,
with alpha from the mesh's silhouette; the two polar views are left out (their image roll is
not verified here).
"""
from __future__ import annotations

from fancy123.conventions import Convention

SCALE_FACTOR = 1.15  # mesh_render.py set_mesh: 2 x bounding radius after normalisation
ORTHO_EXTENT = 0.6  # ortho_scale 1.2 / 2
CAMERA_DISTANCE = 1.45  # mesh_render.py MeshRender camera_distance
FOREGROUND_RATIO = 0.85  # preprocessors.py ImageProcessorV2 border_ratio 0.15
PAINT_AZIMUTHS = (0, 90, 180, 270, 0, 180)  # texgen/pipelines.py candidate_camera_azims
PAINT_ELEVATIONS = (0, 0, 0, 0, 90, -90)  # texgen/pipelines.py candidate_camera_elevs

HUNYUAN3D = Convention(
    name="hunyuan3d", elevations=(0, 0, 0, 0), azimuths=(0, 90, 180, 270), distance=CAMERA_DISTANCE,
    fov_y_deg=None, ortho_extent=ORTHO_EXTENT, view_res=512, background=(1.0, 1.0, 1.0), grid=(1, 4),
    input_distance=CAMERA_DISTANCE, input_fov_y_deg=None,
    # the input is the azimuth-0 paint view: only its elevation is uncertain
    elevation_absolute=True, azimuth_absolute=False,
    foreground_ratio=FOREGROUND_RATIO,
    notes="texture.glb / mesh.glb Y up, front +Z, normalised on import to the paint frame (radius 0.575); "
          "run mode saves the paint stage's 4 side views: orthographic extent 0.6, distance 1.45")
