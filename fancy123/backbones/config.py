"""Settings of the built-in backbones (``backbone.<key>=...``), free of torch so the registry
can import them at start-up. Keys that repeat a top-level setting (``input``, ``input_res``,
``seed``) follow it unless set here."""
from __future__ import annotations

from dataclasses import dataclass

from ..config import param


@dataclass
class InputPictureSettings:
    """How a backbone that reads files prepares the input picture (each follows the top-level
    setting of the same name); ``mesh`` and every backbone plugin's settings extend it."""

    input_res: int = param(512, "side of the recentred input image (pixels)", ge=16, follows="${input_res}")
    input_background_removal: str | None = param(None, "null (the picture must be RGBA) or rembg",
                                                 choices=["rembg"], follows="${input_background_removal}")
    input_background_model: str | None = param(None, "the background-removal model file; null = rembg's cache",
                                               follows="${input_background_model}")


@dataclass
class MeshBackboneConfig(InputPictureSettings):
    """A mesh and MV images produced elsewhere, read as that tool writes them (``backbone=mesh``)."""

    mesh: str = param("", "path of the mesh (OBJ/GLB/PLY)", required=True)
    views: str | None = param(None, "MV grid PNG, or a folder of per-view PNGs; null = none")
    normals: str | None = param(None, "MV normal grid PNG in the views' layout (rgb = (n + 1) / 2, camera-space "
                                      "OpenGL axes, e.g. InstantMesh's <name>_normal.png), or a folder of "
                                      "per-view PNGs; needs views; null = none")
    convention: str = param("instantmesh", "whose layout and frame the files use (fancy123.conventions)")
    frame: str = param("convention", "convention: the mesh is in the backbone's own frame, as it writes it; "
                                     "project: already Y up with the input view on +Z",
                       choices=["convention", "project"])
    input: str | None = param(None, "the input picture the mesh was made from", follows="${input}")


@dataclass
class SimulatedBackboneConfig:
    """A ground-truth scan with seeded, controlled backbone defects (SPEC section 5;
    ``backbone=simulated``; each default and its reason: ``docs/simulated.md``). Every defect
    draws from its own random stream (per seed, object and defect) and 0 turns it off.
    Pixel amounts are pixels of an MV tile; spatial scales are fractions of the tile side.
    Evaluation only: the ground truth is kept where only evaluation reads it."""

    object: str | None = param(None, "GSO-layout folder (model.obj + texture); null = the bundled example")
    convention: str = param("instantmesh", "whose MV cameras, background and frame to simulate")
    input_elevation: float = param(0.0, "elevation of the input camera (degrees, GT frame)", ge=-90, le=90)
    input_azimuth: float = param(-30.0, "azimuth of the input camera (degrees, GT frame); kept in the "
                                        "backbone's frame when the convention's azimuth is absolute, else "
                                        "rotated to 0")
    input_res: int = param(512, "input image size (pixels)", ge=16, follows="${input_res}")
    view_res: int | None = param(None, "MV tile size (pixels); null = the convention's", ge=16)
    # MV images
    mv_warp_px: float = param(3.0, "RMS of each MV view's smooth misalignment (random Fourier modes, "
                                   "0.5-2.5 cycles per tile), pixels", ge=0)
    mv_warp_fine_px: float = param(1.0, "RMS of each MV view's fine misalignment (wavelength 1 / "
                                        "mv_warp_fine_cycles of the tile), pixels", ge=0)
    mv_warp_fine_cycles: float = param(16.0, "centre wave number of the fine misalignment, cycles per tile "
                                             "side (band +-25%)", ge=1)
    mv_color_jitter: float = param(0.03, "std of each view's colour gain, offset and white balance", ge=0, le=0.5)
    mv_detail_noise: float = param(0.3, "RMS log-gain of each view's fine-detail contrast (smooth random field)",
                                   ge=0, le=2)
    # MV normal maps (their view's misalignment, plus the following)
    normal_residual_px: float = param(1.0, "RMS of each normal map's own smooth misalignment, pixels", ge=0)
    normal_noise_deg: float = param(5.0, "RMS angle of each normal map's smooth angular noise, degrees", ge=0, le=45)
    normal_noise_scale: float = param(0.05, "correlation length of the normal noise, fraction of the tile side",
                                      gt=0, le=1)
    # initial mesh
    remesh_faces: int = param(50000, "target face count of the re-meshed initial mesh", ge=100)
    geometry_smooth: float = param(0.02, "loss of relief: surface low-pass std, world units (radius 1); "
                                         "volume kept; 0 = none", ge=0, le=0.5)
    flatten: float = param(0.1, "depth compression along the input view axis; 0 = none", ge=0, lt=1)
    distort: float = param(0.3, "relative low-frequency shape distortion (squeeze + bulge); 0 = none",
                           ge=0, lt=0.5)
    blur: float = param(0.02, "colour low-pass std along the surface, world units (radius 1); 0 = sharp", ge=0)
    seed: int = param(0, "seed of the simulated defects", ge=0, follows="${seed}")
