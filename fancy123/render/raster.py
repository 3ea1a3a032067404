"""``rasterize``: triangle ids by a numba z-buffer on the CPU, barycentrics in torch.

The id search (``_kernels.py``) is not differentiable; the perspective-correct barycentrics
and NDC depth are recomputed in torch from the clip coordinates of the hit triangle, so
gradients flow to vertex positions. On CUDA inputs the id search runs on the CPU (the clip
coordinates are copied over, the ids copied back); everything differentiable stays on the
input's device.
"""
from __future__ import annotations

import numpy as np
import torch

from . import _kernels
from ._fused import BaryFunction

BAND_ROWS = 8  # rows per task of the merge and compaction passes: enough tasks to keep both cores busy
FUSED = True   # CPU tensors use the fused numba kernels (False: the plain torch path CUDA uses)


def check_clip_faces(clip: torch.Tensor, faces: torch.Tensor) -> None:
    """Raise ValueError for clip/faces shapes or indices that cannot be rasterised."""
    if clip.ndim != 3 or clip.shape[-1] != 4:
        raise ValueError(f"clip must be (N, V, 4) homogeneous clip coordinates, got {tuple(clip.shape)}")
    if not clip.is_floating_point():
        raise ValueError(f"clip must be floating point, got {clip.dtype}")
    if faces.ndim != 2 or faces.shape[-1] != 3:
        raise ValueError(f"faces must be (F, 3) vertex indices, got {tuple(faces.shape)}")
    if faces.dtype.is_floating_point:
        raise ValueError(f"faces must be integer, got {faces.dtype}")
    if faces.numel():
        lo, hi = face_index_range(faces)
        if lo < 0 or hi >= clip.shape[1]:
            raise ValueError(f"face indices out of range [0, {clip.shape[1]}) (min {lo}, max {hi})")


def _for_last_faces(store: list, faces: torch.Tensor, compute):
    """``compute(faces)``, remembered in ``store`` for the last faces tensor and version (an
    optimisation loop renders the same faces hundreds of times; holding the tensor keeps its
    storage from being reused by another)."""
    if store and store[0] is faces and store[1] == faces._version:
        return store[2]
    value = compute(faces)
    store[:] = [faces, faces._version, value]
    return value


_RANGE_CACHE: list = []
_INT32_CACHE: list = []


def face_index_range(faces: torch.Tensor) -> tuple[int, int]:
    """(min, max) of ``faces`` (remembered for the last faces tensor)."""
    return _for_last_faces(_RANGE_CACHE, faces, lambda f: (int(f.min()), int(f.max())))


def faces_int32(faces: torch.Tensor) -> np.ndarray:
    """(F, 3) int32 numpy copy of ``faces`` for the id search (remembered for the last faces
    tensor)."""
    return _for_last_faces(_INT32_CACHE, faces, lambda f: f.to("cpu", torch.int32).contiguous().numpy())


def pixel_ndc(flat_pix: torch.Tensor, height: int, width: int, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """NDC (x, y) of pixel centres for flat pixel indices into (N, H, W); each (P,)."""
    col = (flat_pix % width).to(dtype)
    row = ((flat_pix // width) % height).to(dtype)
    return (2 * col + 1) / width - 1, 1 - (2 * row + 1) / height


def perspective_barycentrics(tri_clip: torch.Tensor, px: torch.Tensor, py: torch.Tensor
                             ) -> tuple[torch.Tensor, torch.Tensor]:
    """Perspective-correct barycentrics of NDC points on triangles given in clip space.

    The point ``sum b_i c_i`` projects to (px, py) when ``sum b_i (x_i - px w_i) = 0`` and
    ``sum b_i (y_i - py w_i) = 0``, so b is the normalised cross product of those two
    rows. This never divides by a vertex's w, so it is valid for triangles crossing the
    near plane too.

    Args:
        tri_clip: (P, 3, 4) clip coordinates of each pixel's triangle.
        px, py: (P,) pixel-centre NDC coordinates.
    Returns:
        bary (P, 3) (1/3 each where the triangle is degenerate, never NaN) and
        zndc (P,) = z / w at the pixel.
    """
    a = tri_clip[..., 0] - px[:, None] * tri_clip[..., 3]
    d = tri_clip[..., 1] - py[:, None] * tri_clip[..., 3]
    u = torch.stack([a[:, 1] * d[:, 2] - a[:, 2] * d[:, 1],
                     a[:, 2] * d[:, 0] - a[:, 0] * d[:, 2],
                     a[:, 0] * d[:, 1] - a[:, 1] * d[:, 0]], -1)
    s = u.sum(-1, keepdim=True)
    ok = s.abs() > torch.finfo(s.dtype).tiny * 1e6
    # double where: the unused branch must not produce inf/NaN gradients
    bary = torch.where(ok, u / torch.where(ok, s, torch.ones_like(s)), torch.full_like(u, 1.0 / 3.0))
    z = (bary * tri_clip[..., 2]).sum(-1)
    w = (bary * tri_clip[..., 3]).sum(-1)
    w_ok = w.abs() > 1e-12
    zndc = torch.where(w_ok, z / torch.where(w_ok, w, torch.ones_like(w)), torch.ones_like(z))
    return bary, zndc


class Raster:
    """The result of :func:`rasterize` for N views of one mesh.

    Public attributes (dense, (N, H, W) images, row 0 = top):
        tri_id: (N, H, W) int64 face index, -1 on background.
        bary: (N, H, W, 3) perspective-correct barycentrics (zeros on background),
            differentiable w.r.t. the clip coordinates.
        zndc: (N, H, W) NDC depth z / w, differentiable; **1.0 (the far plane) on background**.
        mask: (N, H, W) bool foreground.
        resolution: (H, W).

    Internally it keeps the sparse foreground form (flat pixel indices, faces, barycentrics)
    that ``interpolate``/``antialias`` use, and caches gathers and the antialias edge search,
    so re-rendering the same geometry with new colours costs only colour gathers and blends.
    """

    def __init__(self, tri_id: torch.Tensor, depth: torch.Tensor, fg_pix: torch.Tensor, fg_face: torch.Tensor,
                 fg_bary: torch.Tensor, fg_zndc: torch.Tensor, faces: torch.Tensor, clip: torch.Tensor):
        """``tri_id``: (N, H, W) integer ids, int64, or int32 as the CPU id search writes them
        (half the memory traffic for the kernels that read them; ``tri_id`` converts on access)."""
        self._tri_id = tri_id
        self._tri_id64: torch.Tensor | None = tri_id if tri_id.dtype == torch.int64 else None
        self.resolution = (int(tri_id.shape[1]), int(tri_id.shape[2]))
        self.num_views = int(tri_id.shape[0])
        self.num_vertices = int(clip.shape[1])
        self._depth = depth          # (N, H, W) non-differentiable z-buffer, +inf background
        self._fg_pix = fg_pix        # (P,) flat index into N*H*W
        self._fg_face = fg_face      # (P,) int64 face index
        self._fg_bary = fg_bary      # (P, 3) differentiable
        self._fg_zndc = fg_zndc      # (P,) differentiable
        self._faces = faces
        self._clip = clip.detach()   # geometry the ids were found for (antialias edge search)
        self._vidx_cache: tuple | None = None
        self._bary_dense: torch.Tensor | None = None
        self._zndc_dense: torch.Tensor | None = None
        self.aa_cache = None         # filled by antialias
        self._fg_view_t: torch.Tensor | None = None

    @property
    def _fg_view(self) -> torch.Tensor:
        """(P,) int64 view index of each foreground pixel."""
        if self._fg_view_t is None:
            self._fg_view_t = self._fg_pix // (self.resolution[0] * self.resolution[1])
        return self._fg_view_t

    @property
    def tri_id(self) -> torch.Tensor:
        if self._tri_id64 is None:
            self._tri_id64 = self._tri_id.to(torch.int64)
        return self._tri_id64

    @property
    def ids_for_kernels(self) -> np.ndarray:
        """The (N, H, W) id image as a numpy array in its stored dtype (CPU rasters)."""
        return self._tri_id.numpy()

    @property
    def mask(self) -> torch.Tensor:
        return self._tri_id >= 0

    @property
    def bary(self) -> torch.Tensor:
        if self._bary_dense is None:
            self._bary_dense = self.scatter(self._fg_bary)
        return self._bary_dense

    @property
    def zndc(self) -> torch.Tensor:
        if self._zndc_dense is None:
            self._zndc_dense = self.scatter(self._fg_zndc[:, None], fill=1.0)[..., 0]
        return self._zndc_dense

    def scatter(self, values: torch.Tensor, fill: float = 0.0) -> torch.Tensor:
        """Foreground values (P, C) -> dense (N, H, W, C) with ``fill`` on background (differentiable)."""
        n, (h, w) = self.num_views, self.resolution
        out = torch.full((n * h * w, values.shape[-1]), fill, dtype=values.dtype, device=values.device)
        return out.index_put((self._fg_pix,), values).view(n, h, w, values.shape[-1])

    def corner_index(self, faces: torch.Tensor) -> torch.Tensor:
        """(P, 3) vertex indices of each foreground pixel's triangle under ``faces`` (which
        must have as many triangles as were rasterised); cached for the last faces tensor."""
        c = self._vidx_cache
        if c is not None and c[0] is faces and c[1] == faces._version:
            return c[2]
        if faces.ndim != 2 or faces.shape[0] != self._faces.shape[0]:
            raise ValueError(f"faces {tuple(faces.shape)} does not match the {self._faces.shape[0]} "
                             f"triangles the raster was made with")
        idx = faces.to(device=self._fg_face.device, dtype=torch.int64)[self._fg_face]
        self._vidx_cache = (faces, faces._version, idx)
        return idx


def rasterize(clip: torch.Tensor, faces: torch.Tensor, resolution: int | tuple[int, int]) -> Raster:
    """Rasterise N views of a triangle mesh.

    Args:
        clip: (N, V, 4) float OpenGL clip coordinates (``Cameras.to_clip``); differentiable.
        faces: (F, 3) integer vertex indices.
        resolution: (H, W) or an int for square images.
    Returns:
        :class:`Raster`. Triangles are clipped against the near plane (z >= -w), so meshes
        partly behind the camera render their visible part; fragments beyond the far plane
        (z/w > 1) are dropped. No back-face culling; the top-left fill rule keeps shared
        edges watertight.
    """
    h, w = (resolution, resolution) if isinstance(resolution, int) else (int(resolution[0]), int(resolution[1]))
    if h <= 0 or w <= 0:
        raise ValueError(f"resolution must be positive, got {(h, w)}")
    check_clip_faces(clip, faces)
    n, v = clip.shape[:2]
    device = clip.device
    faces = faces.to(device=device, dtype=torch.int64)
    cnp = clip.detach().to("cpu", torch.float32).contiguous().numpy()
    fnp = faces_int32(faces)
    n_faces = fnp.shape[0]
    fused = device.type == "cpu" and FUSED
    table = clip.reshape(n * v, 4)
    if n_faces == 0 or n == 0:
        ids = np.full((n, h, w), -1, np.int32)
        depth = np.full((n, h, w), np.inf, np.float32)
        fg_pix_np = np.zeros(0, np.int64)
        fg_face_np = np.zeros(0, np.int64)
        vidx_np = np.zeros((0, 3), np.int64)
        pre = (torch.zeros(0, 3, dtype=clip.dtype), torch.zeros(0, dtype=clip.dtype))
    else:
        ids, depth, fg_count, order = _kernels.triangle_ids_full(cnp, fnp, h, w, BAND_ROWS)
        # foreground compaction, and on CPU the barycentrics' forward values, in one pass
        tnp = table.detach().contiguous().numpy() if fused else cnp.reshape(n * v, 4)
        fg_pix_np, fg_face_np, vidx_np, b_np, z_np = _kernels.compact_bary(
            ids, fg_count, fnp, v, tnp, BAND_ROWS, order, fused)
        pre = (torch.from_numpy(b_np), torch.from_numpy(z_np)) if fused else None
    tri_id = torch.from_numpy(ids).to(device)
    depth_t = torch.from_numpy(depth).to(device)
    fg_pix = torch.from_numpy(fg_pix_np).to(device)
    fg_face = torch.from_numpy(fg_face_np).to(device)
    vidx = torch.from_numpy(vidx_np).to(device)                     # (P, 3) faces[fg_face]
    if fused:
        bary, zndc = BaryFunction.apply(table, vidx, fg_pix, h, w, pre, v)
    else:
        corner = vidx + (fg_pix // (h * w))[:, None] * v               # rows of clip.view(N*V, 4)
        px, py = pixel_ndc(fg_pix, h, w, clip.dtype)
        bary, zndc = perspective_barycentrics(table[corner.reshape(-1)].view(-1, 3, 4), px, py)
    r = Raster(tri_id, depth_t, fg_pix, fg_face, bary, zndc, faces, clip)
    r._vidx_cache = (faces, faces._version, vidx)  # corner_index(faces)
    return r
