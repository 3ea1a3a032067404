"""Epipolar tangency of silhouettes: how well a candidate input camera agrees with the backbone's
MV views, measured on the outlines alone (no mesh, no texture).

Where two cameras see an object, a line through the epipole that touches one silhouette maps
(through the fundamental matrix) to a line that touches the other: both are the image of the same
plane through the two camera centres, tangent to the object at a frontier point. The error of a
candidate camera is the mean squared distance by which each transferred tangent misses being
tangent to the other silhouette, over both tangents, both directions and every usable view. It
depends on the cameras and the outlines only, so a backbone mesh whose shape is off (squeezed,
flattened, a wrong top) does not bias it, which the render distance of :mod:`.search` cannot
avoid. It does not see colour: a camera and its half-turned twin can explain the outlines alike,
so :mod:`.search` lets it choose between distant cameras only where it is unambiguous by itself.

A pair is usable when the epipole lies outside both silhouettes (the silhouette spans less than
``MAX_SPREAD`` of the pencil of lines through it): nearly opposite cameras see each other's centre
behind the object. Coordinates are normalised device coordinates (x right, y up, both in [-1, 1];
``fancy123.cameras``), so errors are in units of half the image side.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from ...cameras import Cameras

# a pencil through an epipole inside (or at the edge of) a silhouette has no two tangents
MAX_SPREAD = math.radians(150.0)
# errors above this (NDC; 0.06 = 9.6 px of a 320 px view) count as this: a few bad outline
# points (a view's misalignment, a thin part missing) must not outvote the rest
TRUNCATE = 0.06


def silhouette_outline(alpha: torch.Tensor, max_points: int = 4096) -> torch.Tensor:
    """Outline pixels of ``alpha > 0.5`` as NDC points (P, 2) float64 (x right, y up).

    alpha: (H, W). An outline pixel is a foreground pixel with a background 4-neighbour (or on
    the image border). At most ``max_points``, evenly subsampled (the tangents are extremes, and
    a regular subsample keeps them to within the step)."""
    m = alpha > 0.5
    pad = F.pad(m[None, None].float(), (1, 1, 1, 1))[0, 0] > 0.5
    inner = pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    rows, cols = torch.nonzero(m & ~inner, as_tuple=True)
    if rows.numel() > max_points:
        idx = torch.linspace(0, rows.numel() - 1, max_points, device=rows.device).round().long()
        rows, cols = rows[idx], cols[idx]
    h, w = alpha.shape
    x = (2 * cols.double() + 1) / w - 1
    y = 1 - (2 * rows.double() + 1) / h
    return torch.stack([x, y], -1).cpu()


def ndc_matrices(cams: Cameras) -> torch.Tensor:
    """(N, 3, 4) float64 maps from homogeneous world points to homogeneous NDC (x, y, w):
    the x, y and w rows of the clip matrix (perspective and orthographic alike)."""
    m = cams.full_matrix.double().cpu()
    return m[:, [0, 1, 3], :]


def _centres(P: torch.Tensor) -> torch.Tensor:
    """Homogeneous camera centres (N, 4): the null vectors of (N, 3, 4) camera matrices (a point
    at infinity for an orthographic camera)."""
    return torch.linalg.svd(P, full_matrices=True).Vh[:, -1, :]


def _skew(v: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(v[..., 0])
    return torch.stack([torch.stack([z, -v[..., 2], v[..., 1]], -1),
                        torch.stack([v[..., 2], z, -v[..., 0]], -1),
                        torch.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def _fundamental(P1: torch.Tensor, C1: torch.Tensor, P1_pinv: torch.Tensor, P2: torch.Tensor) -> torch.Tensor:
    """``[P2 C1]_x P2 P1^+`` (N, 3, 3) from cameras P1 (N, 3, 4), their centres C1 (N, 4) and
    pseudo-inverses (N, 4, 3), and cameras P2 (N or 1, 3, 4)."""
    e2 = (P2 @ C1[..., None])[..., 0]
    return _skew(e2) @ P2 @ P1_pinv


def fundamental_matrices(P1: torch.Tensor, P2: torch.Tensor) -> torch.Tensor:
    """(N, 3, 3) with ``x2^T F x1 = 0`` for cameras (N, 3, 4) (the general form
    ``[P2 C1]_x P2 P1^+``, valid for orthographic cameras too)."""
    return _fundamental(P1, _centres(P1), torch.linalg.pinv(P1), P2)


def _pencil_angles(points: torch.Tensor, epipole: torch.Tensor, centroid: torch.Tensor) -> torch.Tensor:
    """Angle (N, P) in (-pi/2, pi/2] of the line through each point (P, 2) and the epipole (N, 3),
    measured in the pencil of lines through the epipole from the line through ``centroid`` (2,).
    Works for epipoles at infinity (parallel lines)."""
    e = F.normalize(epipole, dim=-1)
    ph = torch.cat([points, torch.ones_like(points[:, :1])], -1)
    lines = torch.linalg.cross(e[:, None, :].expand(-1, len(points), -1), ph[None].expand(len(e), -1, -1), dim=-1)
    u = F.normalize(torch.linalg.cross(e, torch.cat([centroid, centroid.new_ones(1)]).expand_as(e), dim=-1), dim=-1)
    v = torch.linalg.cross(e, u, dim=-1)  # the pencil's 2D basis (u, v), both orthogonal to e
    ang = torch.atan2((lines * v[:, None]).sum(-1), (lines * u[:, None]).sum(-1))
    return torch.remainder(ang + math.pi / 2, math.pi) - math.pi / 2


def _tangents(points: torch.Tensor, epipole: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The two tangent points (N, 2, 2) of a silhouette's outline (P, 2) from each epipole (N, 3),
    and whether they exist (N,): the outline spans less than MAX_SPREAD of the pencil."""
    ang = _pencil_angles(points, epipole, points.mean(0))
    lo, hi = ang.argmin(1), ang.argmax(1)
    spread = ang.max(1).values - ang.min(1).values
    return torch.stack([points[lo], points[hi]], 1), spread < MAX_SPREAD


def _miss(lines: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """How far each line (N, K, 3) is from touching the outline (P, 2) (N, K): 0 when the outline
    lies on one side and touches it; else the smaller of how far the outline reaches across it
    and how far it stays away."""
    n = lines[..., :2].norm(dim=-1).clamp_min(1e-12)
    d = (points @ lines[..., :2].transpose(-1, -2) + lines[:, None, :, 2]) / n[:, None, :]  # (N, P, K)
    return torch.minimum(d.min(1).values.abs(), d.max(1).values.abs())


class TangencyScorer:
    """The epipolar tangency error of candidate input cameras against the backbone's MV views.

    ``input_alpha``: (H, W) alpha of the input image; ``view_alpha``: (N_views, H', W') alpha of
    the MV images, seen by ``view_cameras``. A view with an empty silhouette is left out
    (``views_used``: the indices kept). Outlines are extracted once; each :meth:`errors` call
    costs a few small matrix products per candidate and view."""

    def __init__(self, input_alpha: torch.Tensor, view_alpha: torch.Tensor, view_cameras: Cameras):
        self.input_outline = silhouette_outline(input_alpha)
        outlines = [silhouette_outline(a) for a in view_alpha]
        self.views_used = [k for k, o in enumerate(outlines) if len(o) > 0]
        self.view_outlines = [outlines[k] for k in self.views_used]
        self.view_P = ndc_matrices(view_cameras)[self.views_used]
        self.view_C = _centres(self.view_P) if self.views_used else self.view_P.new_zeros(0, 4)
        self.usable = len(self.input_outline) > 0 and len(self.views_used) > 0

    def pairs(self, cams: Cameras):
        """Per view used, for candidate input cameras ``cams`` (N): the view's index, the fundamental
        matrices F (N, 3, 3) with ``x_view^T F x_in = 0``, the input's two tangent points (N, 2, 2)
        and the view's (N, 2, 2), and whether both exist (N,) bool. The candidates' centres and
        pseudo-inverses are computed once for all views, the views' centres once per scorer."""
        P_in = ndc_matrices(cams)
        C_in, pinv_in = _centres(P_in), torch.linalg.pinv(P_in)
        for j, outline in enumerate(self.view_outlines):
            P_v = self.view_P[j:j + 1]
            Fm = _fundamental(P_in, C_in, pinv_in, P_v)
            e_in = P_in @ self.view_C[j]                      # the view's centre in the input (N, 3)
            e_v = (P_v @ C_in[..., None])[..., 0]             # the input's centre in the view (N, 3)
            t_in, ok_in = _tangents(self.input_outline, e_in)
            t_v, ok_v = _tangents(outline, e_v)
            yield self.views_used[j], Fm, t_in, t_v, ok_in & ok_v

    def errors(self, cams: Cameras) -> tuple[torch.Tensor, torch.Tensor]:
        """Per candidate input camera (N of ``cams``) and view used: the four tangency errors
        (N, V, 4) float64 (NDC; both tangents, both directions) and whether the pair is usable
        (N, V) bool."""
        errs, ok = [], []
        for j, (_, Fm, t_in, t_v, ok_pair) in enumerate(self.pairs(cams)):
            ones = torch.ones_like(t_in[..., :1])
            to_view = torch.cat([t_in, ones], -1) @ Fm.transpose(1, 2)    # lines F x_in, (N, 2, 3)
            to_input = torch.cat([t_v, ones], -1) @ Fm                    # lines F^T x_view
            errs.append(torch.cat([_miss(to_view, self.view_outlines[j]), _miss(to_input, self.input_outline)], -1))
            ok.append(ok_pair)
        return torch.stack(errs, 1), torch.stack(ok, 1)

    def cost(self, cams: Cameras) -> np.ndarray:
        """(N,) mean truncated squared tangency error over each candidate's usable pairs. A
        candidate with no usable pair scores the cap, ``TRUNCATE ** 2``: no evidence for it."""
        err, ok = self.errors(cams)
        sq = err.clamp_max(TRUNCATE).square()
        w = ok[..., None].double().expand_as(sq)
        terms = w.sum((1, 2))
        total = (sq * w).sum((1, 2)) / terms.clamp_min(1)
        total[terms == 0] = TRUNCATE ** 2
        return total.numpy()


def mutual_cost(view_alpha: torch.Tensor, view_cameras: Cameras) -> float:
    """The MV views' own tangency error: the mean over views of :meth:`TangencyScorer.cost` of each
    view, at its known camera, against the others (NaN when no view has a usable pair).

    With the cameras right, what is left is the views' misalignment and outline noise, in two
    silhouettes at once; half of it is the level below which an input camera's error (one noisy
    silhouette, the input's being clean) tells nothing."""
    costs = []
    for k in range(len(view_alpha)):
        others = [j for j in range(len(view_alpha)) if j != k]
        scorer = TangencyScorer(view_alpha[k], view_alpha[others], view_cameras[others])
        if not scorer.usable:
            continue
        err, ok = scorer.errors(view_cameras[[k]])
        if bool(ok.any()):
            costs.append(float(scorer.cost(view_cameras[[k]])[0]))
    return float(np.mean(costs)) if costs else math.nan

