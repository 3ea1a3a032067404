"""SF3D's (Stable Fast 3D) convention, in one place: its files, frame, cameras and input.

Read from Stability-AI/stable-fast-3d (commits as read_file gave them; paths in that repository):

- Files (Stability-AI/stable-fast-3d@070ece1:run.py): ``<output-dir>/<idx>/input.png`` (the RGBA
  picture after rembg and ``resize_foreground(image, --foreground-ratio 0.85)``) and
  ``<output-dir>/<idx>/mesh.glb`` (``mesh.export(path, include_normals=True)``). No MV images, no
  renders.
- mesh.glb (Stability-AI/stable-fast-3d@00c3dab:sf3d/system.py, end of ``generate_mesh``):
  UV-unwrapped mesh with a ``PBRMaterial``: ``baseColorTexture`` (albedo, saved as JPEG,
  ``--texture-resolution`` default 1024), ``normalTexture`` (tangent-space bump map, JPEG), scalar
  roughness and metallic factors. The albedo is the colour Fancy123 reads; the normal map is
  ignored.
- Frame: the model works Z up with the input camera on +X
  (Stability-AI/stable-fast-3d@3b0990c:sf3d/utils.py ``default_cond_c2w``: camera axes right = +y,
  up = +z, backward = +x, at (distance, 0, 0)); the export rotates by -90 deg about x, then +90 deg
  about y, i.e. v -> (-y, z, -x), and calls ``tmesh.invert()`` (reverses every face). In the file Y
  is up and the input camera sits on -Z, looking +Z with the image right along -X. Project frame (Y
  up, input view from +Z, right +X) = (-x, y, -z) of the file's: a half turn about Y (det +1), no
  winding change on import.
- Winding: the file's faces are taken as written (``invert`` turns the isosurface's inward faces
  outward; glTF viewers cull back faces and show SF3D's files the right way out).
- Input camera (Stability-AI/stable-fast-3d@00c3dab:sf3d/system.py ``Config``): ``default_distance``
  1.6, ``default_fovy_deg`` 40 (code defaults; the hub config may override), grey 0.5 background
  behind the mask (``background_color``), the image resized to ``cond_image_size``.

SF3D renders nothing of its own (its only output is the textured mesh), so its run mode saves
no views file; a views file in the documented layout (:mod:`fancy123.backbones.views_file`)
put in the sample folder is used when present (e.g. MV images from another generator, with
their cameras). The MV defaults below describe the layout of such a file only.
"""
from __future__ import annotations

from fancy123.conventions import Convention

# file frame (after system.py's export rotation) -> project frame: (-x, y, -z)
SF3D_TO_PROJECT = ((-1, 0, 0), (0, 1, 0), (0, 0, -1))
INPUT_DISTANCE = 1.6  # sf3d/system.py Config.default_distance
INPUT_FOV_Y = 40.0  # sf3d/system.py Config.default_fovy_deg
FOREGROUND_RATIO = 0.85  # run.py --foreground-ratio default

SF3D = Convention(
    name="sf3d", elevations=(0, 0, 0, 0), azimuths=(0, 90, 180, 270), distance=INPUT_DISTANCE,
    fov_y_deg=INPUT_FOV_Y, ortho_extent=None, view_res=256, background=(1.0, 1.0, 1.0), grid=(1, 4),
    input_distance=INPUT_DISTANCE, input_fov_y_deg=INPUT_FOV_Y,
    # Azimuth 0 is the input view (default_cond_c2w). The model is always told elevation 0, so
    # a tilted picture's elevation is not known in its frame: treated as absolute (searched).
    elevation_absolute=True, azimuth_absolute=False,
    mesh_to_project=SF3D_TO_PROJECT, foreground_ratio=FOREGROUND_RATIO,
    notes="no MV images; mesh.glb PBR (albedo + normal map JPEG), Y up with the input on -Z; input camera "
          "distance 1.6, FOV-y 40")
