"""Test helpers for plugin authors: an object whose front, top and side can be told apart.

A backbone adapter's frame is easy to get mirrored or rotated while every round trip through
our own conventions table still passes (the table's error cancels itself). The marker object
makes a frame checkable from outside the table: its front (project +Z, the input view's side)
is red, its top (+Y) green, its +X side blue, and a nub on the +X side makes its silhouette
asymmetric too. A test writes it in a tool's file frame by an axis map transcribed from the
tool's code, imports it, and asks :func:`marker_centroid` where each colour ended up.
"""
from __future__ import annotations

import contextlib

import numpy as np
import torch
import trimesh

from .state import Mesh

MARKERS = {"front": (1.0, 0.0, 0.0), "top": (0.0, 1.0, 0.0), "plus_x": (0.0, 0.0, 1.0)}
BASE_COLOR = (0.6, 0.6, 0.6)


def marker_mesh(subdivisions: int = 4, radius: float = 0.8) -> Mesh:
    """The marker object in the project frame: an icosphere of ``radius`` whose caps facing +Z,
    +Y and +X are red, green and blue (:data:`MARKERS`), the rest grey, with a nub pushed out
    of the +X cap. ``subdivisions`` 4 gives 2562 vertices / 5120 faces. float32 on the CPU."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    n = np.asarray(sphere.vertices, dtype=np.float64)
    colors = np.tile(np.asarray(BASE_COLOR), (len(n), 1))
    for axis, color in zip((2, 1, 0), MARKERS.values()):
        colors[n[:, axis] > 0.75] = color
    bump = 1.0 + 0.35 * np.clip((n[:, 0] - 0.85) / 0.15, 0.0, 1.0)  # the nub: +X only
    vertices = n * radius * bump[:, None]
    return Mesh(torch.as_tensor(vertices, dtype=torch.float32),
                torch.as_tensor(np.asarray(sphere.faces), dtype=torch.int64),
                vertex_colors=torch.as_tensor(colors, dtype=torch.float32))


def marker_centroid(vertices, colors, marker: str, tol: float = 0.25) -> np.ndarray:
    """Mean position (3,) of the vertices coloured like ``marker`` (a key of :data:`MARKERS`)
    within ``tol`` per channel; ``vertices`` and ``colors`` are (V, 3) arrays or tensors.
    ValueError when no vertex has that colour (the colours were lost or remapped)."""
    v = np.asarray(vertices.detach().cpu() if torch.is_tensor(vertices) else vertices, dtype=np.float64)
    c = np.asarray(colors.detach().cpu() if torch.is_tensor(colors) else colors, dtype=np.float64)
    if c.max() > 1.5:  # uint8 colours
        c = c / 255.0
    hit = np.all(np.abs(c[:, :3] - np.asarray(MARKERS[marker])) < tol, axis=1)
    if not hit.any():
        raise ValueError(f"no vertex has the {marker} marker colour {MARKERS[marker]}")
    return v[hit].mean(axis=0)


@contextlib.contextmanager
def registered_conventions(*convs):
    """Register :class:`fancy123.conventions.Convention` objects for the duration of a ``with``
    block, as a plugin would (a runtime plugin on the process-wide manager), then remove them.
    For tests that need a convention the core does not define."""
    from .hookspecs import hookimpl
    from .registry import get_plugin_manager

    class _Conventions:
        @hookimpl
        def fancy123_register_conventions(self, register):
            for conv in convs:
                register(conv)

    pm = get_plugin_manager()
    name = "fancy123.testing:" + ",".join(c.name for c in convs)
    pm.register(_Conventions(), name=name)
    try:
        yield
    finally:
        pm.unregister(name=name)


# Short runs of each built-in enhancer, for backbone-plugin tests (seconds on a CPU).
FAST_ENHANCER_SETTINGS = {
    "appearance": {"iterations": 5, "opt_res": 64},
    "camera_search": {"metric": "mse", "res": 32, "elevation_step": 30.0, "azimuth_step": 45.0, "fine_span": 0.0,
                      "mv_fit_steps": 2, "mv_fit_res": 32, "fov_steps": 2},
    "fidelity": {"iterations": 3, "opt_res": 64, "mv_res": 32},
    "input_mse": {"iterations": 3, "opt_res": 64},
    "geometry": {"rounds": 1, "steps": 2, "opt_res": 32},
}


def applicable_enhancers(backbone: str, settings) -> list[str]:
    """Every registered enhancer that can apply to ``backbone`` with these validated settings
    (its needs are provided and the backbone does not refuse it), in a workable order: those
    that change the geometry first, then the colour stages."""
    from .registry import build_registry
    reg = build_registry()
    comp = reg.get("backbone", backbone)
    provided = comp.provided(settings)
    refused = comp.refuses or {}
    names = [n for n in reg.names("enhancer") if n not in refused
             and (provided is None or reg.get("enhancer", n).needs <= provided)]
    order = {"geometry": 0, "camera_search": 1, "unproject": 2, "appearance": 3, "input_mse": 4, "fidelity": 5}
    return sorted(names, key=lambda n: (order.get(n, 6), n))


def fast_settings(enhancers) -> dict:
    """Dotted ``enhancers.<name>.<key>`` settings making each named enhancer's run short (only
    the keys its registered settings class has)."""
    import dataclasses

    from .registry import build_registry
    reg = build_registry()
    out = {}
    for n in enhancers:
        cls = reg.get("enhancer", n).config
        known = {f.name for f in dataclasses.fields(cls)} if cls is not None else set()
        out.update({f"enhancers.{n}.{k}": v for k, v in FAST_ENHANCER_SETTINGS.get(n, {}).items() if k in known})
    return out


def view_match(mesh, views, background=(1.0, 1.0, 1.0)) -> tuple[float, float]:
    """(silhouette IoU, RGB PSNR in dB) of ``mesh`` rendered at ``views.cameras`` against
    ``views.images`` (alpha > 0.5 for the silhouettes; RGB composited on ``background`` for both)."""
    from .render import render_rgba
    with torch.no_grad():
        rend = render_rgba(mesh, views.cameras, background=background)
    a, b = rend[..., 3] > 0.5, views.images[..., 3] > 0.5
    iou = float((a & b).sum()) / max(1.0, float((a | b).sum()))
    bg = torch.tensor(background, dtype=views.images.dtype)
    target = views.images[..., :3] * views.images[..., 3:] + bg * (1 - views.images[..., 3:])
    mse = float(((rend[..., :3] - target) ** 2).mean())
    return iou, float(10 * np.log10(1.0 / max(mse, 1e-12)))


def texture_vertex_colors(mesh) -> torch.Tensor:
    """(V, 3) float colours of a UV-textured mesh sampled bilinearly at each vertex's UV (UV
    origin bottom-left, texture row 0 at the top): the vertex-colour version of a scan."""
    uv = mesh.uv * 2 - 1
    grid = torch.stack([uv[:, 0], -uv[:, 1]], -1)[None, None]
    tex = mesh.texture.permute(2, 0, 1)[None]
    return torch.nn.functional.grid_sample(tex, grid, align_corners=False)[0, :, 0].T.clamp(0, 1)


def straight_rgba(rgba: torch.Tensor, background=(1.0, 1.0, 1.0)) -> torch.Tensor:
    """A render composited on ``background`` (H, W, 4) as straight-alpha RGBA (what a user's
    cut-out picture holds): the background is taken out where pixels are partly covered."""
    a = rgba[..., 3:]
    bg = torch.tensor(background, dtype=rgba.dtype)
    rgb = torch.where(a > 1e-4, (rgba[..., :3] - bg * (1 - a)) / a.clamp_min(1e-4), torch.zeros_like(rgba[..., :3]))
    return torch.cat([rgb.clamp(0, 1), a], -1)


@contextlib.contextmanager
def stand_in_checkout(folder, files):
    """A folder with empty files at the given relative paths (module names of an upstream tool
    that is not installable here), for run-mode tests that must get past the import to reach
    the weights check; the imported top-level packages are forgotten afterwards."""
    from pathlib import Path
    import sys
    folder = Path(folder)
    for rel in files:
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text("")
    tops = {Path(rel).parts[0].removesuffix(".py") for rel in files}

    def forget():  # e.g. a namespace package of the same name found earlier on sys.path
        for name in [m for m in sys.modules if m.split(".")[0] in tops]:
            del sys.modules[name]
    forget()
    try:
        yield folder
    finally:
        forget()
        while str(folder) in sys.path:
            sys.path.remove(str(folder))
