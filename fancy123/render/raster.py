"""``rasterize`` and its result, :class:`Raster`, with the input checks and per-faces caches
every renderer shares.

The ``torch`` renderer finds triangle ids with a numba z-buffer (``cpu/raster.py``, on the CPU
for every device) and recomputes the perspective-correct barycentrics and NDC depth from the
clip coordinates of the hit triangle, so gradients flow to vertex positions
(``cpu/barycentrics.py`` for CPU tensors, ``reference/raster.py`` otherwise).
"""
from __future__ import annotations

import numpy as np
import torch


def image_size(resolution: int | tuple[int, int]) -> tuple[int, int]:
    """(H, W) from an int (square) or a pair; raises ValueError unless both are positive."""
    h, w = (resolution, resolution) if isinstance(resolution, int) else (int(resolution[0]), int(resolution[1]))
    if h <= 0 or w <= 0:
        raise ValueError(f"resolution must be positive, got {(h, w)}")
    return h, w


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


class Raster:
    """The result of rasterising N views of one mesh (``rasterize`` / ``Renderer.rasterize``).

    Dense (N, H, W) images, row 0 = top:
        tri_id: (N, H, W) int64 face index, -1 on background.
        bary: (N, H, W, 3) perspective-correct barycentrics (zeros on background),
            differentiable w.r.t. the clip coordinates.
        zndc: (N, H, W) NDC depth z / w, differentiable; **1.0 (the far plane) on background**.
        depth: (N, H, W) the z-buffer's NDC depth, not differentiable; **+inf on background**.
        mask: (N, H, W) bool foreground.

    The foreground pixel list (P pixels, sorted by flat index), the sparse form the ops
    work on; index a dense image ``img.view(N * H * W, C)[fg_pix]`` to get its rows:
        fg_pix: (P,) int64 flat index into N*H*W.
        fg_view: (P,) int64 view of each pixel.
        fg_face: (P,) int64 face id of each pixel.
        fg_bary: (P, 3) barycentrics, differentiable.
        fg_zndc: (P,) NDC depth, differentiable.

    And: ``resolution`` (H, W), ``num_views`` N, ``num_vertices`` V, ``faces`` (F, 3) int64 and
    ``clip`` (N, V, 4) (detached) the geometry the ids were found for. Gathers and the antialias
    edge search (``aa_cache``) are cached here, so re-rendering the same geometry with new
    colours costs only colour gathers and blends.
    """

    def __init__(self, tri_id: torch.Tensor, depth: torch.Tensor, fg_pix: torch.Tensor, fg_face: torch.Tensor,
                 fg_bary: torch.Tensor, fg_zndc: torch.Tensor, faces: torch.Tensor, clip: torch.Tensor,
                 corner_index: torch.Tensor | None = None):
        """``tri_id``: (N, H, W) integer ids, int64, or int32 as the CPU id search writes them
        (half the memory traffic for the kernels that read them; ``tri_id`` converts on access).
        ``corner_index``: (P, 3) ``faces[fg_face]`` when the caller has it already."""
        self._tri_id = tri_id
        self._tri_id64: torch.Tensor | None = tri_id if tri_id.dtype == torch.int64 else None
        self.resolution = (int(tri_id.shape[1]), int(tri_id.shape[2]))
        self.num_views = int(tri_id.shape[0])
        self.num_vertices = int(clip.shape[1])
        self.depth = depth
        self.fg_pix = fg_pix
        self.fg_face = fg_face
        self.fg_bary = fg_bary
        self.fg_zndc = fg_zndc
        self.faces = faces
        self.clip = clip.detach()
        self._vidx_cache: tuple | None = None if corner_index is None else (faces, faces._version, corner_index)
        self._bary_dense: torch.Tensor | None = None
        self._zndc_dense: torch.Tensor | None = None
        self._fg_view: torch.Tensor | None = None
        self.aa_cache = None  # the antialias edge search, filled by antialias

    @property
    def fg_view(self) -> torch.Tensor:
        """(P,) int64 view index of each foreground pixel."""
        if self._fg_view is None:
            self._fg_view = self.fg_pix // (self.resolution[0] * self.resolution[1])
        return self._fg_view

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
            self._bary_dense = self.scatter(self.fg_bary)
        return self._bary_dense

    @property
    def zndc(self) -> torch.Tensor:
        if self._zndc_dense is None:
            self._zndc_dense = self.scatter(self.fg_zndc[:, None], fill=1.0)[..., 0]
        return self._zndc_dense

    def scatter(self, values: torch.Tensor, fill: float = 0.0) -> torch.Tensor:
        """Foreground values (P, C) -> dense (N, H, W, C) with ``fill`` on background (differentiable)."""
        n, (h, w) = self.num_views, self.resolution
        out = torch.full((n * h * w, values.shape[-1]), fill, dtype=values.dtype, device=values.device)
        return out.index_put((self.fg_pix,), values).view(n, h, w, values.shape[-1])

    def corner_index(self, faces: torch.Tensor) -> torch.Tensor:
        """(P, 3) vertex indices of each foreground pixel's triangle under ``faces`` (which
        must have as many triangles as were rasterised); cached for the last faces tensor."""
        c = self._vidx_cache
        if c is not None and c[0] is faces and c[1] == faces._version:
            return c[2]
        if faces.ndim != 2 or faces.shape[0] != self.faces.shape[0]:
            raise ValueError(f"faces {tuple(faces.shape)} does not match the {self.faces.shape[0]} "
                             f"triangles the raster was made with")
        idx = faces.to(device=self.fg_face.device, dtype=torch.int64)[self.fg_face]
        self._vidx_cache = (faces, faces._version, idx)
        return idx


def rasterize(clip: torch.Tensor, faces: torch.Tensor, resolution: int | tuple[int, int]) -> Raster:
    """Rasterise N views of a triangle mesh (the default renderer's ``rasterize``).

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
    from .torch_backend import default_renderer
    return default_renderer().rasterize(clip, faces, resolution)
