"""View layouts, cameras and mesh frames of backbones: the Convention record and its lookup.

The core defines only InstantMesh's (read from its public code); each other backbone's lives
in its plugin package, read from that tool's code and tested there by rendering a known object
laid out the way the tool writes it. Angles are in degrees in the project frame
(``fancy123.cameras``): Y up, the input view looks from +Z (azimuth 0).

Conventions are registered through the ``fancy123_register_conventions`` hook, so a backbone
plugin adds its own without touching the core; the built-in one below registers through the
same hook (``fancy123.builtins.conventions``). Look one up with :func:`get_convention`.
"""
from __future__ import annotations

import math

from dataclasses import dataclass, field

import numpy as np

from .cameras import Cameras
from .state import InputError


@dataclass(frozen=True)
class Convention:
    """How one backbone lays out and sees its multiview (MV) images.

    Attributes:
        name: registry name (``backbone.convention``).
        elevations, azimuths: per MV view, degrees; azimuth relative to the input view.
        distance: camera distance of the MV views.
        fov_y_deg: vertical field of view (perspective), or None for orthographic.
        ortho_extent: half-height of the orthographic view volume, or None.
        view_res: side of one square MV tile in pixels.
        background: RGB in [0, 1] that the backbone composites its images on.
        grid: (rows, cols) of the saved MV grid image, tiles row-major; None if never saved.
        input_distance, input_fov_y_deg: the camera assumed for the input image.
        elevation_absolute, azimuth_absolute: whether the MV angles are absolute in the
            backbone's frame (camera search searches the relative ones).
        mesh_to_project: 3x3 linear map from the mesh file's frame to the project frame
            (det -1 means the file is mirrored and faces must be flipped).
        foreground_ratio: how much of the input image the object fills after recentring.
        input_aligned: False when the backbone's output is not posed like the input picture
            (TRELLIS): the camera search then searches azimuth, elevation and field of view.
        object_radius: bounding radius of an object in the backbone's frame as its views frame it
            (the simulated backbone scales its ground truth to it; :func:`framed_radius`).
    """

    name: str
    elevations: tuple[float, ...]
    azimuths: tuple[float, ...]
    distance: float
    fov_y_deg: float | None
    ortho_extent: float | None
    view_res: int
    background: tuple[float, float, float]
    grid: tuple[int, int] | None
    input_distance: float
    input_fov_y_deg: float | None
    elevation_absolute: bool
    azimuth_absolute: bool
    mesh_to_project: tuple[tuple[float, float, float], ...] = ((1, 0, 0), (0, 1, 0), (0, 0, 1))
    foreground_ratio: float = 0.85
    input_aligned: bool = True
    object_radius: float = 1.0
    notes: str = field(default="", compare=False)

    @property
    def num_views(self) -> int:
        return len(self.elevations)

    @property
    def orthographic(self) -> bool:
        return self.fov_y_deg is None

    def mv_cameras(self, res: int | None = None, device=None) -> Cameras:
        """The MV cameras at tile size ``res`` (default ``view_res``)."""
        return Cameras.from_orbit(self.elevations, self.azimuths, self.distance, res or self.view_res,
                                  fov_y_deg=self.fov_y_deg, ortho_extent=self.ortho_extent, device=device)

    def input_cameras(self, elevation: float = 0.0, azimuth: float = 0.0, res: int = 512, device=None) -> Cameras:
        """A camera for the input image at the given angles."""
        if self.input_fov_y_deg is None:
            return Cameras.from_orbit([elevation], [azimuth], self.input_distance, res,
                                      ortho_extent=self.ortho_extent, device=device)
        return Cameras.from_orbit([elevation], [azimuth], self.input_distance, res,
                                  fov_y_deg=self.input_fov_y_deg, device=device)

    def mesh_matrix(self) -> np.ndarray:
        return np.asarray(self.mesh_to_project, dtype=np.float64)


def framed_radius(distance: float, fov_y_deg: float, fill: float) -> float:
    """Radius of a sphere at the origin whose outline spans ``fill`` of the height of a
    perspective view from ``distance`` with vertical field of view ``fov_y_deg``: the bounding
    radius of an object framed as a backbone's recentred input (``fill`` = ``foreground_ratio``)."""
    half = math.atan(fill * math.tan(math.radians(fov_y_deg) / 2))  # the outline's half-angle
    return distance * math.sin(half)


def get_convention(name: str) -> Convention:
    """The convention registered under ``name`` (by a built-in or an installed plugin)."""
    from .registry import conventions
    known = conventions()
    try:
        return known[name]
    except KeyError:
        raise InputError(f"unknown convention {name!r}; known: {', '.join(sorted(known))} "
                         f"(a backbone plugin registers its own through fancy123_register_conventions)") from None


def convention_names() -> list[str]:
    """Every registered convention's name, sorted."""
    from .registry import conventions
    return sorted(conventions())


# InstantMesh + Zero123++ v1.2 (TencentARC/InstantMesh run.py, src/utils/camera_util.py).
# Internal frame Z up with the input on +X; project = (y, z, x) of it. run.py's save_obj writes
# (x, y, -z) with reversed winding, so file -> internal is (x, y, -z) and file -> project is
# (y, -z, x): a mirror (det -1), faces flipped on load.
INSTANTMESH = Convention(
    name="instantmesh", elevations=(20, -10, 20, -10, 20, -10), azimuths=(30, 90, 150, 210, 270, 330),
    distance=4.0, fov_y_deg=30.0, ortho_extent=None, view_res=320, background=(1.0, 1.0, 1.0), grid=(3, 2),
    input_distance=4.0, input_fov_y_deg=30.0, elevation_absolute=True, azimuth_absolute=False,
    mesh_to_project=((0, 1, 0), (0, 0, -1), (1, 0, 0)),
    notes="6 views 320^2 in a 640x960 PNG (3 rows x 2 cols), FOV 30, radius 4, white")

# Registered by fancy123.builtins.conventions through the same hook a backbone plugin uses. The
# core keeps only InstantMesh's (the default of the ``mesh`` and ``simulated`` backbones); every
# other backbone's convention lives in its plugin package (plugins/fancy123-<name>).
BUILTIN_CONVENTIONS = (INSTANTMESH,)
