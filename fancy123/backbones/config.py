"""Settings of the built-in backbones (``backbone.<key>=...``), free of torch so the registry
can import them at start-up. Keys that repeat a top-level setting (``input``, ``input_res``,
``seed``) follow it unless set here."""
from __future__ import annotations

from dataclasses import dataclass

from ..config import param


@dataclass
class MeshBackboneConfig:
    """A mesh and MV images produced elsewhere, read as that tool writes them (``backbone=mesh``)."""

    mesh: str = param("", "path of the mesh (OBJ/GLB/PLY)", required=True)
    views: str | None = param(None, "MV grid PNG, or a folder of per-view PNGs; null = none")
    convention: str = param("instantmesh", "whose layout and frame the files use (fancy123.conventions)")
    frame: str = param("convention", "convention: the mesh is in the backbone's own frame, as it writes it; "
                                     "project: already Y up with the input view on +Z",
                       choices=["convention", "project"])
    input: str | None = param(None, "the input picture the mesh was made from", follows="${input}")
    input_res: int = param(512, "side of the recentred input image (pixels)", ge=16, follows="${input_res}")
    input_background_removal: str | None = param(None, "null (the picture must be RGBA) or rembg",
                                                 choices=["rembg"], follows="${input_background_removal}")


@dataclass
class SimulatedBackboneConfig:
    """A ground-truth scan with seeded, controlled backbone defects (SPEC section 5;
    ``backbone=simulated``). Evaluation only: the ground truth is kept where only evaluation reads it."""

    object: str | None = param(None, "GSO-layout folder (model.obj + texture); null = the bundled example")
    convention: str = param("instantmesh", "whose MV cameras, background and frame to simulate")
    input_elevation: float = param(0.0, "elevation of the input camera (degrees, GT frame)", ge=-90, le=90)
    input_azimuth: float = param(-30.0, "azimuth of the input camera (degrees, GT frame)")
    input_res: int = param(512, "input image size (pixels)", ge=16, follows="${input_res}")
    view_res: int | None = param(None, "MV tile size (pixels); null = the convention's", ge=16)
    mv_warp_px: float = param(3.0, "RMS of each MV image's smooth random displacement, pixels of a tile", ge=0)
    mv_warp_nodes: int = param(4, "lattice size of the random warp (lower = smoother)", ge=2)
    remesh_faces: int = param(50000, "target face count of the re-meshed initial mesh", ge=100)
    distort: float = param(0.08, "relative low-frequency shape distortion; 0 = none", ge=0, lt=0.5)
    blur: float = param(0.02, "colour low-pass std along the surface, world units (radius 1); 0 = sharp", ge=0)
    seed: int = param(0, "seed of the simulated defects", ge=0, follows="${seed}")
