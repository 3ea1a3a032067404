"""The optimisation of ``geometry``: rounds of steps on the vertex positions, a remeshing after
each round.

Loss (SPEC section 4) at the MV cameras, views at ``opt_res``:
``w_normal MSE(n_render, n_map | foreground) + w_alpha MSE(coverage, alpha)
+ w_expand 0.5 mean ||(v + n_v).detach() - v||^2 + w_laplacian mean ||L v||^2``.
The normals are compared in world space, the frame of ``Views.normals``: the squared difference
of two unit vectors is the same in every rotated frame, so this equals the camera-space loss of
the reference code. The foreground is where the map has a normal (alpha > 0.5) and the mesh
covers the pixel; the coverage term moves the outline.

``optimizer="largesteps"``: the variables are ``u = (I + lambda L) v`` (largesteps'
``to_differential``) and positions come back through its differentiable Cholesky solve
(``largesteps.solvers``, what ``from_differential`` calls), stepped by its ``AdamUniform``: one
step moves a smooth field of vertices, so a 50k-face mesh follows the normals in tens of steps
without crumpling.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import torch
import torch.nn.functional as F

from ...geometry import laplacian_energy, uniform_laplacian
from ...state import Mesh, Views
from .config import GeometryConfig
from .remesh import mesh_quality, remesh, target_edge_length, transfer_attributes

log = logging.getLogger(__name__)


@dataclass
class RefineResult:
    """mesh: the refined mesh (vertex colours carried over); extra: (V, C) carried attributes
    (e.g. the state's base colours) or None; losses: total loss per step (all rounds);
    terms: the loss terms at the first and last step; remeshed: rounds whose remeshing ran;
    stopped: why the loop stopped early (a non-finite loss or gradient), else None."""

    mesh: Mesh
    extra: torch.Tensor | None = None
    losses: list[float] = field(default_factory=list)
    terms_first: dict[str, float] = field(default_factory=dict)
    terms_last: dict[str, float] = field(default_factory=dict)
    remeshed: int = 0
    stopped: str | None = None
    seconds: float = 0.0
    quality: dict[str, float] = field(default_factory=dict)


def target_maps(views: Views, res: int, device) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, res, res, 3) unit normal maps and (N, res, res) alpha of ``views`` at ``res``
    (area-downsampled; a pixel has a normal where its area-mean normal is longer than 0.5)."""
    alpha = views.alpha.to(device)[:, None]
    normals = views.normals.to(device).permute(0, 3, 1, 2)
    if views.images.shape[1] != res:
        alpha = F.interpolate(alpha, size=(res, res), mode="area")
        normals = F.interpolate(normals, size=(res, res), mode="area")
    normals = normals.permute(0, 2, 3, 1)
    valid = normals.norm(dim=-1) > 0.5
    return F.normalize(normals, dim=-1, eps=1e-12) * valid[..., None], alpha[:, 0]


def render_normals_alpha(renderer, vertices: torch.Tensor, faces: torch.Tensor, cameras
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One rasterisation for both renders: (N, H, W, 3) unit world-space vertex-normal render,
    (N, H, W) antialiased coverage and (N, H, W) bool covered pixels."""
    mesh = Mesh(vertices, faces)
    clip = cameras.to_clip(vertices)
    rast = renderer.rasterize(clip, faces, cameras.resolution)
    vn = mesh.vertex_normals()
    attr = torch.cat([vn, torch.ones_like(vn[:, :1])], -1)
    img = renderer.interpolate(attr, rast, faces)
    alpha = renderer.antialias(img[..., 3:], rast, clip, faces)[..., 0]
    return F.normalize(img[..., :3], dim=-1, eps=1e-12), alpha, rast.mask


def _system_matrix(faces: torch.Tensor, nv: int, lam: float) -> torch.Tensor:
    """``I + lam L`` (V, V) float32 torch sparse COO, L the graph Laplacian (degree - adjacency)
    that largesteps' ``compute_matrix`` builds (which creates its matrices on CUDA only)."""
    f = faces.detach().cpu().numpy().astype(np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 0)
    e = np.concatenate([e, e[:, ::-1]], 0)
    adj = sp.coo_matrix((np.ones(e.shape[0]), (e[:, 0], e[:, 1])), shape=(nv, nv)).tocsr()
    adj.data[:] = 1.0
    lap = sp.diags(np.asarray(adj.sum(1)).reshape(-1)) - adj
    m = (sp.identity(nv) + lam * lap).tocoo()
    idx = torch.from_numpy(np.stack([m.row, m.col]).astype(np.int64))
    return torch.sparse_coo_tensor(idx, torch.from_numpy(m.data.astype(np.float32)), (nv, nv),
                                   device=faces.device, check_invariants=False).coalesce()


class _Round:
    """The variables, optimiser and operators of one topology."""

    def __init__(self, vertices: torch.Tensor, faces: torch.Tensor, cfg: GeometryConfig, lr: float):
        self.faces = faces
        self.lap = uniform_laplacian(faces, vertices.shape[0], dtype=torch.float32)
        if cfg.optimizer == "largesteps":
            from largesteps.optimize import AdamUniform
            from largesteps.parameterize import to_differential
            from largesteps.solvers import CholeskySolver

            self.matrix = _system_matrix(faces, vertices.shape[0], cfg.smoothness)
            # held here rather than in largesteps' solver cache, which is keyed by id(matrix)
            self.solver = CholeskySolver(self.matrix)
            self.var = to_differential(self.matrix, vertices.detach()).requires_grad_(True)
            self.opt = AdamUniform([self.var], lr=lr)
        else:
            self.matrix = self.solver = None
            self.var = vertices.detach().clone().requires_grad_(True)
            self.opt = torch.optim.Adam([self.var], lr=lr)

    def positions(self) -> torch.Tensor:
        if self.solver is None:
            return self.var
        from largesteps.solvers import solve
        return solve(self.solver, self.var)  # largesteps' from_differential, without its cache


def loss_terms(renderer, vertices: torch.Tensor, faces: torch.Tensor, lap, cameras, t_normals: torch.Tensor,
               t_alpha: torch.Tensor) -> dict[str, torch.Tensor]:
    """The four loss terms (scalars) of positions (V, 3) against targets at ``cameras``."""
    normals, alpha, covered = render_normals_alpha(renderer, vertices, faces, cameras)
    fg = (t_normals.norm(dim=-1) > 0.5) & (t_alpha > 0.5)
    both = (fg & covered)[..., None]
    n_fg = max(int(fg.sum()), 1)
    normal = ((normals - t_normals).square() * both).sum() / (3 * n_fg)
    vn = Mesh(vertices, faces).vertex_normals()
    expand = 0.5 * ((vertices + vn).detach() - vertices).square().sum(-1).mean()
    return {"normal": normal, "alpha": (alpha - t_alpha).square().mean(), "expand": expand,
            "laplacian": laplacian_energy(lap, vertices)}


def refine_geometry(mesh: Mesh, views: Views, cfg: GeometryConfig, renderer=None,
                    extra: torch.Tensor | None = None, progress: bool = False) -> RefineResult:
    """Optimise ``mesh``'s vertices toward ``views.normals`` (world space) and ``views.alpha``;
    remesh after every round toward ``cfg.target_faces`` (0: the input's count), carrying the
    vertex colours and ``extra`` ((V, C), e.g. base colours) by nearest-surface transfer.

    A non-finite loss or gradient ends the loop: the last finite positions are kept (and
    remeshed), never NaN ones."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    if renderer is None:
        from ...render.torch_backend import default_renderer
        renderer = default_renderer()
    r = renderer
    dev = mesh.device
    res = min(cfg.opt_res, int(views.images.shape[1]))
    cams = views.cameras.to(dev).with_resolution(res)
    t_normals, t_alpha = target_maps(views, res, dev)
    weights = {"normal": cfg.w_normal, "alpha": cfg.w_alpha, "expand": cfg.w_expand, "laplacian": cfg.w_laplacian}
    verts = mesh.vertices.detach().float()
    faces = mesh.faces
    colors = None if mesh.vertex_colors is None else mesh.vertex_colors.detach()
    result = RefineResult(mesh, extra)
    nf = cfg.target_faces or mesh.num_faces
    lr = cfg.lr
    bar = tqdm(total=cfg.rounds * cfg.steps, desc="geometry", disable=not progress, leave=False)
    for rnd in range(cfg.rounds):
        state = _Round(verts, faces, cfg, lr)
        for _ in range(cfg.steps):
            state.opt.zero_grad(set_to_none=True)
            v = state.positions()
            terms = loss_terms(r, v, faces, state.lap, cams, t_normals, t_alpha)
            loss = sum(weights[k] * t for k, t in terms.items())
            value = float(loss.detach())
            if not math.isfinite(value):
                result.stopped = f"non-finite loss at step {len(result.losses)}"
                break
            loss.backward()
            if not bool(torch.isfinite(state.var.grad).all()):
                result.stopped = f"non-finite gradient at step {len(result.losses)}"
                break
            verts = v.detach()
            result.losses.append(value)
            current = {k: float(t.detach()) for k, t in terms.items()}
            result.terms_first = result.terms_first or current
            result.terms_last = current
            state.opt.step()
            lr *= cfg.lr_decay
            for g in state.opt.param_groups:
                g["lr"] = lr
            bar.update(1)
        if result.stopped is None:
            with torch.no_grad():  # the positions after this round's last step
                last = state.positions().detach()
            if bool(torch.isfinite(last).all()):
                verts = last
        verts, faces, colors, result.extra, done = _remesh_step(verts, faces, colors, result.extra, nf, cfg)
        result.remeshed += int(done)
        if result.stopped is not None:
            break
    bar.close()
    v64, f64 = verts.double().cpu().numpy(), faces.cpu().numpy()
    result.quality = mesh_quality(v64, f64)
    result.mesh = Mesh(verts.to(mesh.vertices.dtype).contiguous(), faces, colors)
    result.seconds = time.perf_counter() - t0
    return result


def _remesh_step(verts: torch.Tensor, faces: torch.Tensor, colors, extra, target_faces: int, cfg: GeometryConfig):
    """Remesh toward ``target_faces``; colours and ``extra`` follow by nearest-surface transfer.
    Returns the new (verts, faces, colors, extra, whether the remeshing ran)."""
    v = verts.double().cpu().numpy()
    f = faces.cpu().numpy()
    out = remesh(v, f, target_edge_length(v, f, target_faces), cfg.remesh_iterations)
    if out is None:
        log.warning("geometry: the mesh is not edge-manifold; optimising without remeshing")
        return verts, faces, colors, extra, False
    v2, f2 = out
    attrs = [a for a in (colors, extra) if a is not None]
    moved = []
    if attrs:
        stacked = torch.cat([a.detach().double().cpu() for a in attrs], -1).numpy()
        carried = torch.from_numpy(transfer_attributes(v, f, stacked, v2))
        c0 = 0
        for a in attrs:
            moved.append(carried[:, c0:c0 + a.shape[1]].to(device=a.device, dtype=a.dtype))
            c0 += a.shape[1]
    it = iter(moved)
    colors = next(it) if colors is not None else None
    extra = next(it) if extra is not None else None
    dev = verts.device
    return (torch.from_numpy(v2).to(device=dev, dtype=torch.float32), torch.from_numpy(f2).to(dev), colors, extra,
            True)
