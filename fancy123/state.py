"""The typed data that flows through the pipeline: meshes, views and the pipeline state.

All tensors are torch tensors on one device; float tensors are float32 unless noted.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import torch

from .cameras import Cameras
from .errors import InputError  # noqa: F401  (re-exported: components raise it from here)

# Largest accepted |coordinate|: areas and normals square coordinates, and float32 ends near 3e38.
MAX_COORDINATE = 1e15


@dataclass
class Mesh:
    """A triangle mesh.

    Attributes:
        vertices: (V, 3) float positions in the project frame (Y up, input view from +Z).
        faces: (F, 3) int64 vertex indices, counter-clockwise seen from outside.
        vertex_colors: optional (V, 3) float RGB in [0, 1] (sRGB-encoded, as images are).
        uv: optional (V, 2) float texture coordinates, origin bottom-left (OBJ/glTF after flip).
        texture: optional (H, W, 3) float RGB in [0, 1]; row 0 is the top of the image.
    """

    vertices: torch.Tensor
    faces: torch.Tensor
    vertex_colors: torch.Tensor | None = None
    uv: torch.Tensor | None = None
    texture: torch.Tensor | None = None

    @property
    def device(self) -> torch.device:
        return self.vertices.device

    @property
    def num_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def num_faces(self) -> int:
        return int(self.faces.shape[0])

    def to(self, device) -> "Mesh":
        def mv(t):
            return None if t is None else t.to(device)
        return Mesh(mv(self.vertices), mv(self.faces), mv(self.vertex_colors), mv(self.uv), mv(self.texture))

    def clone(self) -> "Mesh":
        def cp(t):
            return None if t is None else t.detach().clone()
        return Mesh(cp(self.vertices), cp(self.faces), cp(self.vertex_colors), cp(self.uv), cp(self.texture))

    def with_(self, **changes) -> "Mesh":
        """A copy with some fields replaced (tensors are shared, not copied)."""
        return replace(self, **changes)

    def face_normals(self) -> torch.Tensor:
        """Unit face normals (F, 3); zero for degenerate faces."""
        v = self.vertices[self.faces]
        n = torch.linalg.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        return torch.nn.functional.normalize(n, dim=-1, eps=1e-20)

    def vertex_normals(self) -> torch.Tensor:
        """Area-weighted unit vertex normals (V, 3), differentiable w.r.t. vertices."""
        v = self.vertices[self.faces]
        n = torch.linalg.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # length = 2 * area
        acc = torch.zeros_like(self.vertices).index_add_(0, self.faces.reshape(-1), n.repeat_interleave(3, 0))
        return torch.nn.functional.normalize(acc, dim=-1, eps=1e-20)

    def validate(self, source: str = "mesh") -> None:
        """Raise InputError naming ``source`` when the mesh cannot be used."""
        if self.vertices.ndim != 2 or self.vertices.shape[-1] != 3:
            raise InputError(f"{source}: vertices must be (V, 3), got {tuple(self.vertices.shape)}")
        if self.faces.ndim != 2 or self.faces.shape[-1] != 3:
            raise InputError(f"{source}: faces must be triangles (F, 3), got {tuple(self.faces.shape)}")
        if self.num_vertices == 0 or self.num_faces == 0:
            raise InputError(f"{source}: the mesh is empty ({self.num_vertices} vertices, {self.num_faces} faces)")
        if not torch.isfinite(self.vertices).all():
            bad = int((~torch.isfinite(self.vertices)).any(-1).sum())
            raise InputError(f"{source}: {bad} vertices are NaN or infinite")
        largest = float(self.vertices.abs().max())
        if largest > MAX_COORDINATE:  # squared in areas and normals: beyond float32's range
            raise InputError(f"{source}: coordinates up to {largest:.3g}, beyond {MAX_COORDINATE:.0e}, overflow float32 "
                             "areas and normals; rescale the mesh (a unit bounding box is what backbones write)")
        if int(self.faces.min()) < 0 or int(self.faces.max()) >= self.num_vertices:
            raise InputError(f"{source}: face indices out of range [0, {self.num_vertices}) "
                             f"(min {int(self.faces.min())}, max {int(self.faces.max())})")
        if self.vertex_colors is not None:
            if self.vertex_colors.shape != (self.num_vertices, 3):
                raise InputError(f"{source}: vertex colours must be (V, 3), got {tuple(self.vertex_colors.shape)}")
            if not torch.isfinite(self.vertex_colors).all():
                raise InputError(f"{source}: vertex colours contain NaN or infinite values")
        v = self.vertices[self.faces]
        area2 = torch.linalg.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]).norm(dim=-1)
        scale = float((self.vertices.max(0).values - self.vertices.min(0).values).max()) or 1.0
        if bool((area2 <= 1e-12 * scale * scale).all()):
            raise InputError(f"{source}: every face has zero area")


@dataclass
class Views:
    """N images of the object with their cameras (the backbone's multiview images).

    Attributes:
        images: (N, H, W, 4) float RGBA in [0, 1], straight (not premultiplied) colour.
        cameras: N cameras with resolution (H, W).
        normals: optional (N, H, W, 3) float normal maps in world coordinates, unit length
            on the foreground.
    """

    images: torch.Tensor
    cameras: Cameras
    normals: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if self.images.ndim != 4 or self.images.shape[-1] != 4:
            raise InputError(f"views must be (N, H, W, 4) RGBA, got {tuple(self.images.shape)}")
        if self.images.shape[0] != len(self.cameras):
            raise InputError(f"{self.images.shape[0]} view images but {len(self.cameras)} cameras")
        if tuple(self.images.shape[1:3]) != tuple(self.cameras.resolution):
            raise InputError(f"view images are {tuple(self.images.shape[1:3])} but cameras render "
                             f"{tuple(self.cameras.resolution)}")
        if self.normals is not None and self.normals.shape[:3] != self.images.shape[:3]:
            raise InputError(f"normal maps {tuple(self.normals.shape)} do not match images "
                             f"{tuple(self.images.shape)}")

    def __len__(self) -> int:
        return self.images.shape[0]

    @property
    def rgb(self) -> torch.Tensor:
        return self.images[..., :3]

    @property
    def alpha(self) -> torch.Tensor:
        return self.images[..., 3]

    def to(self, device) -> "Views":
        return Views(self.images.to(device), self.cameras.to(device),
                     None if self.normals is None else self.normals.to(device))


@dataclass
class StageRecord:
    """What one stage did: its name, wall time in seconds and a snapshot of its output mesh."""

    name: str
    seconds: float
    mesh: Mesh
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class State:
    """Everything an enhancer may read and change.

    Attributes:
        input_image: (H, W, 4) float RGBA in [0, 1], the user's picture (recentred).
        mesh: the current mesh.
        convention: name of the backbone convention (``fancy123.conventions``).
        views: the backbone's multiview images, if it has any.
        input_camera: the input image's camera if known (else the camera search finds it).
        history: one record per stage run so far (the backbone first).
        artifacts: named extra outputs of stages (images to save, per-stage diagnostics).
        base_colors: (V, 3) the backbone's own vertex colours on the current mesh's vertices
            (taken from ``mesh`` when the state is made, None if it has none). Stages that
            keep unseen vertices' colours use these, so their result does not depend on which
            stages ran before; a stage that changes the topology must carry them over.
        backbone_frame: (4, 4) float64 affine taking project-frame points to the frame and scale
            of the backbone's own output file (set by a backbone that changed them on import;
            ``output.frame=backbone`` writes the final mesh through it), None for the identity.

    The ground truth never lives here: evaluation gets it from the backbone's output
    separately, so no enhancer can read it.
    """

    input_image: torch.Tensor
    mesh: Mesh
    convention: str
    views: Views | None = None
    input_camera: Cameras | None = None
    history: list[StageRecord] = field(default_factory=list)
    artifacts: dict[str, Any] = field(default_factory=dict)
    base_colors: torch.Tensor | None = None
    backbone_frame: Any = None

    def __post_init__(self) -> None:
        if self.base_colors is None and self.mesh.vertex_colors is not None:
            self.base_colors = self.mesh.vertex_colors.detach().clone()

    @property
    def device(self) -> torch.device:
        return self.mesh.device

    def colors_for_unseen(self) -> torch.Tensor | None:
        """(V, 3) colours for vertices no view colours: :attr:`base_colors` when they fit the
        current mesh, else the mesh's own colours (None if it has none)."""
        if self.base_colors is not None and self.base_colors.shape[0] == self.mesh.num_vertices:
            return self.base_colors.to(self.mesh.device)
        return self.mesh.vertex_colors

    @property
    def stages_run(self) -> list[str]:
        return [r.name for r in self.history]

    def to(self, device) -> "State":
        """The same state with every tensor on ``device`` (history snapshots stay where they are)."""
        return replace(self, input_image=self.input_image.to(device), mesh=self.mesh.to(device),
                       views=None if self.views is None else self.views.to(device),
                       input_camera=None if self.input_camera is None else self.input_camera.to(device),
                       base_colors=None if self.base_colors is None else self.base_colors.to(device))
