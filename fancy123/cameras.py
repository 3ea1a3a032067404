"""Cameras in the project frame (Y up, the input view looks from +Z).

A camera at elevation ``e``, azimuth ``a`` (degrees) and distance ``r`` sits at
``(r cos e sin a, r sin e, r cos e cos a)``, looks at the origin with up +Y, and uses
OpenGL camera axes (x right, y up, looking down -z). Clip space is OpenGL's; pixel
``(row, col)`` has its centre at NDC ``x = (2 col + 1) / W - 1``, ``y = 1 - (2 row + 1) / H``
(row 0 is the top of the image).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import torch

PERSPECTIVE = "perspective"
ORTHOGRAPHIC = "orthographic"


def camera_position(elevation: torch.Tensor, azimuth: torch.Tensor, distance: torch.Tensor) -> torch.Tensor:
    """Camera centres from spherical coordinates in degrees. Shapes (N,) -> (N, 3)."""
    e = torch.deg2rad(elevation)
    a = torch.deg2rad(azimuth)
    return torch.stack(
        [distance * torch.cos(e) * torch.sin(a), distance * torch.sin(e), distance * torch.cos(e) * torch.cos(a)], -1
    )


def look_at(eye: torch.Tensor, target: torch.Tensor | None = None, up: torch.Tensor | None = None) -> torch.Tensor:
    """World-to-camera matrices (N, 4, 4) for cameras at ``eye`` (N, 3) looking at ``target``.

    Differentiable w.r.t. ``eye`` (the camera search optimises it). Up defaults to +Y; when the
    view direction is parallel to up (elevation +-90) -Z or +Z is used instead so the basis stays valid.
    """
    n = eye.shape[0]
    target = torch.zeros_like(eye) if target is None else target.expand_as(eye)
    if up is None:
        up = eye.new_tensor([0.0, 1.0, 0.0]).expand_as(eye)
    forward = torch.nn.functional.normalize(target - eye, dim=-1)  # camera looks along -z_cam
    parallel = torch.linalg.cross(forward, up).norm(dim=-1, keepdim=True) < 1e-6
    alt_up = eye.new_tensor([0.0, 0.0, -1.0]).expand_as(eye) * torch.sign(forward[:, 1:2] + 1e-12)
    up = torch.where(parallel, alt_up, up)
    right = torch.nn.functional.normalize(torch.linalg.cross(forward, up), dim=-1)
    true_up = torch.linalg.cross(right, forward)
    rot = torch.stack([right, true_up, -forward], dim=1)  # rows: camera axes in world coords
    trans = -(rot @ eye.unsqueeze(-1)).squeeze(-1)
    m = torch.zeros(n, 4, 4, dtype=eye.dtype, device=eye.device)
    m[:, :3, :3] = rot
    m[:, :3, 3] = trans
    m[:, 3, 3] = 1.0
    return m


def perspective_projection(fov_y_deg: float, aspect: float = 1.0, near: float = 0.1, far: float = 100.0,
                           dtype=torch.float32, device=None) -> torch.Tensor:
    """OpenGL perspective projection (4, 4); ``aspect`` = width / height."""
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2)
    p = torch.zeros(4, 4, dtype=dtype, device=device)
    p[0, 0] = f / aspect
    p[1, 1] = f
    p[2, 2] = (far + near) / (near - far)
    p[2, 3] = 2 * far * near / (near - far)
    p[3, 2] = -1.0
    return p


def orthographic_projection(extent: float, aspect: float = 1.0, near: float = 0.1, far: float = 100.0,
                            dtype=torch.float32, device=None) -> torch.Tensor:
    """OpenGL orthographic projection (4, 4): the view spans ``[-extent, extent]`` vertically."""
    p = torch.zeros(4, 4, dtype=dtype, device=device)
    p[0, 0] = 1.0 / (extent * aspect)
    p[1, 1] = 1.0 / extent
    p[2, 2] = -2.0 / (far - near)
    p[2, 3] = -(far + near) / (far - near)
    p[3, 3] = 1.0
    return p


@dataclass
class Cameras:
    """A batch of N pinhole or orthographic cameras sharing one image size.

    Attributes:
        world_to_cam: (N, 4, 4) float, OpenGL camera axes.
        projection: (N, 4, 4) float, OpenGL clip-space projection.
        resolution: (height, width) in pixels.
        kind: ``"perspective"`` or ``"orthographic"``.
    """

    world_to_cam: torch.Tensor
    projection: torch.Tensor
    resolution: tuple[int, int]
    kind: str = PERSPECTIVE

    def __post_init__(self) -> None:
        if self.world_to_cam.ndim != 3 or self.world_to_cam.shape[1:] != (4, 4):
            raise ValueError(f"world_to_cam must be (N, 4, 4), got {tuple(self.world_to_cam.shape)}")
        if self.projection.shape != self.world_to_cam.shape:
            raise ValueError(
                f"projection {tuple(self.projection.shape)} does not match world_to_cam {tuple(self.world_to_cam.shape)}")
        if self.kind not in (PERSPECTIVE, ORTHOGRAPHIC):
            raise ValueError(f"unknown camera kind {self.kind!r}")
        self.resolution = (int(self.resolution[0]), int(self.resolution[1]))

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_orbit(cls, elevation: Sequence[float] | torch.Tensor, azimuth: Sequence[float] | torch.Tensor,
                   distance: float | Sequence[float] | torch.Tensor, resolution: int | tuple[int, int],
                   fov_y_deg: float | None = None, ortho_extent: float | None = None,
                   device=None, dtype=torch.float32) -> "Cameras":
        """Cameras on a sphere around the origin (degrees), perspective (``fov_y_deg``) or
        orthographic (``ortho_extent``: half-height of the view in world units)."""
        if (fov_y_deg is None) == (ortho_extent is None):
            raise ValueError("give exactly one of fov_y_deg (perspective) or ortho_extent (orthographic)")
        el = torch.as_tensor(elevation, dtype=dtype, device=device).reshape(-1)
        az = torch.as_tensor(azimuth, dtype=dtype, device=device).reshape(-1)
        if el.shape != az.shape:
            raise ValueError(f"{el.numel()} elevations but {az.numel()} azimuths")
        dist = torch.as_tensor(distance, dtype=dtype, device=device).reshape(-1).expand_as(el)
        return cls.from_eye(camera_position(el, az, dist), resolution, fov_y_deg, ortho_extent)

    @classmethod
    def from_eye(cls, eye: torch.Tensor, resolution: int | tuple[int, int], fov_y_deg: float | None = None,
                 ortho_extent: float | None = None) -> "Cameras":
        """Cameras at ``eye`` (N, 3) looking at the origin with up +Y (differentiable w.r.t. eye)."""
        res = (resolution, resolution) if isinstance(resolution, int) else tuple(resolution)
        aspect = res[1] / res[0]
        if fov_y_deg is not None:
            proj = perspective_projection(fov_y_deg, aspect, dtype=eye.dtype, device=eye.device)
            kind = PERSPECTIVE
        else:
            proj = orthographic_projection(ortho_extent, aspect, dtype=eye.dtype, device=eye.device)
            kind = ORTHOGRAPHIC
        n = eye.shape[0]
        return cls(look_at(eye), proj.expand(n, 4, 4).clone(), res, kind)

    # -- queries ---------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.world_to_cam.shape[0]

    def __getitem__(self, idx) -> "Cameras":
        if isinstance(idx, int):
            idx = slice(idx, idx + 1)
        return replace(self, world_to_cam=self.world_to_cam[idx], projection=self.projection[idx])

    @property
    def device(self) -> torch.device:
        return self.world_to_cam.device

    def to(self, device) -> "Cameras":
        return replace(self, world_to_cam=self.world_to_cam.to(device), projection=self.projection.to(device))

    def with_resolution(self, resolution: int | tuple[int, int]) -> "Cameras":
        """Same cameras rendering at another size (aspect must stay the same)."""
        res = (resolution, resolution) if isinstance(resolution, int) else tuple(resolution)
        return replace(self, resolution=res)

    def intrinsics(self) -> torch.Tensor:
        """Pixel intrinsics (N, 3, 3) ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (rows down,
        pixel centres at +0.5). For orthographic cameras fx, fy are pixels per world unit."""
        h, w = self.resolution
        k = torch.zeros(len(self), 3, 3, dtype=self.projection.dtype, device=self.device)
        k[:, 0, 0] = self.projection[:, 0, 0] * w / 2
        k[:, 1, 1] = self.projection[:, 1, 1] * h / 2
        k[:, 0, 2] = w / 2
        k[:, 1, 2] = h / 2
        k[:, 2, 2] = 1
        return k

    @property
    def full_matrix(self) -> torch.Tensor:
        """projection @ world_to_cam, (N, 4, 4)."""
        return self.projection @ self.world_to_cam

    @property
    def centers(self) -> torch.Tensor:
        """Camera centres in world coordinates (N, 3)."""
        rot = self.world_to_cam[:, :3, :3]
        t = self.world_to_cam[:, :3, 3:]
        return -(rot.transpose(1, 2) @ t).squeeze(-1)

    def view_directions(self, points: torch.Tensor) -> torch.Tensor:
        """Unit vectors from world points (P, 3) toward each camera, (N, P, 3).

        Perspective: toward the camera centre; orthographic: the constant backward axis."""
        if self.kind == ORTHOGRAPHIC:
            back = self.world_to_cam[:, 2, :3]  # camera +z (pointing backwards) in world coords
            return back[:, None, :].expand(-1, points.shape[0], -1)
        return torch.nn.functional.normalize(self.centers[:, None, :] - points[None], dim=-1)

    def to_clip(self, points: torch.Tensor) -> torch.Tensor:
        """World points (P, 3) or (N, P, 3) -> homogeneous clip coordinates (N, P, 4)."""
        m = self.full_matrix
        n = len(self)
        if points.ndim == 2 and points.device.type == "cpu" and m.dtype == points.dtype:
            from .camera_transform import TransformFunction  # numba: imported on first use
            return TransformFunction.apply(m, points)
        if points.ndim == 2:
            # one GEMM for all views, x @ M[:3]^T + M[3] (no [x, 1] concatenation, no per-view
            # copies of the points): (P, 3) @ (3, N*4) -> (P, N, 4) -> (N, P, 4)
            out = torch.addmm(m[:, :, 3].reshape(1, -1), points, m[:, :, :3].reshape(n * 4, 3).t())
            return out.view(points.shape[0], n, 4).transpose(0, 1).contiguous()
        return torch.baddbmm(m[:, None, :, 3], points, m[:, :, :3].transpose(1, 2))

    def to_camera(self, points: torch.Tensor) -> torch.Tensor:
        """World points (P, 3) -> camera-space points (N, P, 3)."""
        return points[None] @ self.world_to_cam[:, :3, :3].transpose(1, 2) + self.world_to_cam[:, None, :3, 3]

    def project(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World points (P, 3) -> pixel coordinates (N, P, 2) as (x = col, y = row), continuous
        with pixel centres at +0.5, and view depth (N, P) (distance along the viewing axis)."""
        clip = self.to_clip(points)
        ndc = clip[..., :2] / clip[..., 3:4]
        h, w = self.resolution
        px = torch.stack([(ndc[..., 0] + 1) * 0.5 * w, (1 - ndc[..., 1]) * 0.5 * h], -1)
        depth = -self.to_camera(points)[..., 2]
        return px, depth


def camera_azimuth(cameras: Cameras) -> float:
    """Azimuth (degrees, :func:`camera_position`'s: atan2(x, z)) of the first camera's centre."""
    eye = cameras.centers[0].double()
    return float(torch.rad2deg(torch.atan2(eye[0], eye[2])))


def camera_elevation(cameras: Cameras) -> float:
    """Elevation (degrees) of the first camera's centre seen from the origin."""
    eye = cameras.centers[0].double()
    return float(torch.rad2deg(torch.asin(eye[1] / eye.norm())))
