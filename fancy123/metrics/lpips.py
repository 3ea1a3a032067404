"""LPIPS (Zhang et al., CVPR 2018), v0.1 linear heads on AlexNet or VGG16, in plain torch.

No torchvision: the backbone convolutions are rebuilt here and filled from one flat state
dict (``conv<i>.weight/bias`` + ``lin<j>.weight``, layout in ``shared/weights/README.md``).
"""
from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from .. import paths

# (out_channels, kernel, stride, padding) per conv; "M" = max-pool (kernel, stride).
_ALEX = [(64, 11, 4, 2), "M3", (192, 5, 1, 2), "M3", (384, 3, 1, 1), (256, 3, 1, 1), (256, 3, 1, 1)]
_ALEX_TAPS = (0, 1, 2, 3, 4)  # tap after the ReLU of these conv indices
_VGG = [(64,), (64,), "M2", (128,), (128,), "M2", (256,), (256,), (256,), "M2",
        (512,), (512,), (512,), "M2", (512,), (512,), (512,)]
_VGG_TAPS = (1, 3, 6, 9, 12)

_SPECS = {"alex": (_ALEX, _ALEX_TAPS), "vgg": (_VGG, _VGG_TAPS)}
_FILES = {"alex": "lpips_alex.pth", "vgg": "lpips_vgg.pth"}
# torchvision checkpoint names and the ``features.<i>`` index of each conv, for conversion.
_TV_FILES = {"alex": "alexnet-owt-7be5be79.pth", "vgg": "vgg16-397923af.pth"}
_TV_CONV_IDX = {"alex": (0, 3, 6, 8, 10), "vgg": (0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28)}

# LPIPS input scaling layer (applied to images in [-1, 1]).
_SHIFT = (-0.030, -0.088, -0.188)
_SCALE = (0.458, 0.448, 0.450)


def _layer_shapes(net: str) -> dict[str, tuple[int, ...]]:
    """Expected state-dict key -> shape for ``net``."""
    layers, taps = _SPECS[net]
    shapes: dict[str, tuple[int, ...]] = {}
    cin, i = 3, 0
    tap_channels = []
    for layer in layers:
        if isinstance(layer, str):
            continue
        cout, k = layer[0], (layer[1] if len(layer) > 1 else 3)
        shapes[f"conv{i}.weight"] = (cout, cin, k, k)
        shapes[f"conv{i}.bias"] = (cout,)
        if i in taps:
            tap_channels.append(cout)
        cin, i = cout, i + 1
    for j, c in enumerate(tap_channels):
        shapes[f"lin{j}.weight"] = (1, c, 1, 1)
    return shapes


def check_state_dict(state: dict, net: str, source: str = "state dict") -> None:
    """Raise ValueError naming missing, unexpected and mis-shaped keys of an LPIPS state dict."""
    want = _layer_shapes(net)
    missing = sorted(set(want) - set(state))
    extra = sorted(set(state) - set(want))
    wrong = [f"{k}: {tuple(state[k].shape)} (want {want[k]})"
             for k in want if k in state and tuple(state[k].shape) != want[k]]
    if missing or extra or wrong:
        parts = []
        if missing:
            parts.append(f"missing {missing}")
        if extra:
            parts.append(f"unexpected {extra}")
        if wrong:
            parts.append("wrong shapes " + "; ".join(wrong))
        raise ValueError(f"{source} is not an LPIPS-{net} network: " + ", ".join(parts))


def _torch_hub_checkpoints() -> list[Path]:
    dirs = [Path(torch.hub.get_dir()) / "checkpoints", Path.home() / ".cache" / "torch" / "hub" / "checkpoints"]
    out: list[Path] = []
    for d in dirs:
        if d not in out:
            out.append(d)
    return out


def _lpips_package_dir() -> Path | None:
    # find_spec does not import the package (importing it would pull in torchvision).
    try:
        spec = importlib.util.find_spec("lpips")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def _convert_torchvision(net: str, backbone: Path, heads: Path) -> dict[str, torch.Tensor]:
    """Flat LPIPS state dict from a torchvision backbone checkpoint and ``lpips`` package heads."""
    tv = torch.load(backbone, map_location="cpu", weights_only=True)
    lin = torch.load(heads, map_location="cpu", weights_only=True)
    out = {}
    for i, idx in enumerate(_TV_CONV_IDX[net]):
        out[f"conv{i}.weight"] = tv[f"features.{idx}.weight"]
        out[f"conv{i}.bias"] = tv[f"features.{idx}.bias"]
    for j in range(5):
        # lpips' NetLinLayer is Sequential(Dropout, Conv1x1): the conv is ``model.1``.
        key = next((k for k in (f"lin{j}.model.1.weight", f"lin{j}.model.0.weight") if k in lin), None)
        if key is None:
            raise ValueError(f"{heads}: no linear head lin{j} (keys: {sorted(lin)[:6]}...)")
        out[f"lin{j}.weight"] = lin[key]
    return {k: v.float() for k, v in out.items()}


def resolve_weights(net: str = "alex", weights_path: str | os.PathLike | None = None) -> Path | tuple[Path, Path]:
    """Where the LPIPS-``net`` weights come from.

    Order: ``weights_path`` -> ``fancy123.paths.weights_dir() / lpips_<net>.pth`` -> torchvision's
    cached backbone plus the ``lpips`` package's v0.1 head (returned as a (backbone, head) pair).

    Raises:
        FileNotFoundError: nothing found (or ``weights_path`` given but missing).
    """
    if net not in _SPECS:
        raise ValueError(f"unknown LPIPS net {net!r}: use 'alex' or 'vgg'")
    found = paths.weight_file(_FILES[net], weights_path, "LPIPS weights")
    if found is not None:
        return found
    wdir = paths.weights_dir()
    pkg = _lpips_package_dir()
    if pkg is not None and (pkg / "weights" / "v0.1" / f"{net}.pth").is_file():
        for d in _torch_hub_checkpoints():
            if (d / _TV_FILES[net]).is_file():
                return d / _TV_FILES[net], pkg / "weights" / "v0.1" / f"{net}.pth"
    where = wdir if wdir is not None else paths.REPO_ROOT.parent / "shared" / "weights"
    raise FileNotFoundError(f"LPIPS weights not found: put {_FILES[net]} in {where} or set FANCY123_WEIGHTS_DIR")


def load_state_dict(net: str = "alex", weights_path: str | os.PathLike | None = None) -> dict[str, torch.Tensor]:
    """The flat, checked LPIPS-``net`` state dict (see :func:`resolve_weights` for the lookup)."""
    src = resolve_weights(net, weights_path)
    if isinstance(src, tuple):
        state = _convert_torchvision(net, *src)
        name = f"{src[0]} + {src[1]}"
    else:
        state = torch.load(src, map_location="cpu", weights_only=True)
        name = str(src)
        if not isinstance(state, dict):
            raise ValueError(f"{src}: expected a dict of tensors, got {type(state).__name__}")
    check_state_dict(state, net, name)
    return state


class LPIPS(nn.Module):
    """LPIPS distance. ``forward(x, y)``: x, y (N, 3, H, W) float RGB in [-1, 1] -> (N,) distances.

    Differentiable with respect to the inputs; the parameters are frozen (``requires_grad=False``).
    Distances are the sum over the 5 taps of the spatial mean of the head-weighted squared
    difference of channel-unit-normalised features. Works at any size the backbone accepts
    (AlexNet needs H, W >= 32 or so; the last tap must be non-empty).
    """

    def __init__(self, net: str = "alex", weights_path: str | os.PathLike | None = None):
        super().__init__()
        state = load_state_dict(net, weights_path)
        self.net = net
        layers, self.taps = _SPECS[net]
        self.convs = nn.ModuleList()
        self._plan: list = []  # ("conv", i, stride, pad) or ("pool", k)
        cin, i = 3, 0
        for layer in layers:
            if isinstance(layer, str):
                self._plan.append(("pool", int(layer[1:])))
                continue
            cout, k, s, p = layer if len(layer) == 4 else (layer[0], 3, 1, 1)
            self.convs.append(nn.Conv2d(cin, cout, k, stride=s, padding=p))
            self._plan.append(("conv", i))
            cin, i = cout, i + 1
        self.lins = nn.ParameterList([nn.Parameter(torch.empty(state[f"lin{j}.weight"].shape)) for j in range(5)])
        with torch.no_grad():
            for i, conv in enumerate(self.convs):
                conv.weight.copy_(state[f"conv{i}.weight"])
                conv.bias.copy_(state[f"conv{i}.bias"])
            for j, lin in enumerate(self.lins):
                lin.copy_(state[f"lin{j}.weight"])
        self.register_buffer("shift", torch.tensor(_SHIFT).view(1, 3, 1, 1))
        self.register_buffer("scale", torch.tensor(_SCALE).view(1, 3, 1, 1))
        self.requires_grad_(False)
        self.eval()

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The 5 tapped ReLU activations for (N, 3, H, W) inputs in [-1, 1]."""
        h = (x - self.shift) / self.scale
        feats = []
        for step in self._plan:
            if step[0] == "pool":
                k = step[1]
                h = F.max_pool2d(h, kernel_size=k, stride=2)
            else:
                h = F.relu(self.convs[step[1]](h))
                if step[1] in self.taps:
                    feats.append(h)
        return feats

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        if x.shape != y.shape or x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"LPIPS wants two (N, 3, H, W) images, got {tuple(x.shape)} and {tuple(y.shape)}")
        # One backbone pass over both images (batched) halves the kernel launches.
        feats = self.features(torch.cat([x, y], 0))
        n = x.shape[0]
        total = x.new_zeros(n)
        for f, w in zip(feats, self.lins):
            f = f / (f.pow(2).sum(1, keepdim=True).sqrt() + 1e-10)
            d = (f[:n] - f[n:]).pow(2)
            total = total + F.conv2d(d, w).mean(dim=(1, 2, 3))
        return total


_CACHE: dict[tuple[str, str, str], LPIPS] = {}


def get_lpips(net: str = "alex", weights_path: str | os.PathLike | None = None, device=None) -> LPIPS:
    """A shared, frozen LPIPS network for (net, resolved weights, device); built on first use."""
    src = resolve_weights(net, weights_path)
    dev = torch.device(device) if device is not None else torch.device("cpu")
    key = (net, str(src), str(dev))
    model = _CACHE.get(key)
    if model is None:
        model = LPIPS(net, src if not isinstance(src, tuple) else None).to(dev)
        _CACHE[key] = model
    return model


def lpips_metric(pred: torch.Tensor, target: torch.Tensor, net: str = "alex",
                 weights_path: str | os.PathLike | None = None, chunk: int | None = None) -> float:
    """Mean LPIPS over views.

    Args:
        pred, target: (N, H, W, 3) float RGB in [0, 1].
        net: "alex" or "vgg".
        chunk: views per forward pass; default 8 for alex, 4 for vgg (bounds activation memory:
            VGG at 512^2 needs ~1 GB per 4 views).
    """
    if pred.shape != target.shape or pred.ndim != 4 or pred.shape[-1] != 3:
        raise ValueError(f"lpips wants two (N, H, W, 3) images, got {tuple(pred.shape)} and {tuple(target.shape)}")
    model = get_lpips(net, weights_path, pred.device)
    chunk = chunk or (8 if net == "alex" else 4)
    total = 0.0
    with torch.no_grad():
        for i in range(0, pred.shape[0], chunk):
            a = pred[i:i + chunk].permute(0, 3, 1, 2).float() * 2 - 1
            b = target[i:i + chunk].permute(0, 3, 1, 2).float() * 2 - 1
            total += float(model(a, b).sum())
    return total / pred.shape[0]


def lpips_alex(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Mean LPIPS (AlexNet) over (N, H, W, 3) [0, 1] views."""
    return lpips_metric(pred, target, "alex")


def lpips_vgg(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Mean LPIPS (VGG16) over (N, H, W, 3) [0, 1] views."""
    return lpips_metric(pred, target, "vgg")


def weight_files(net: str = "alex") -> list[Path]:
    """The file(s) the LPIPS-``net`` weights are read from (:func:`resolve_weights`)."""
    src = resolve_weights(net)
    return list(src) if isinstance(src, tuple) else [src]


lpips_alex.kind = "image"
lpips_vgg.kind = "image"
lpips_metric.kind = "image"
lpips_alex.weight_files = lambda: weight_files("alex")
lpips_vgg.weight_files = lambda: weight_files("vgg")

METRICS = {"lpips": lpips_alex, "lpips_vgg": lpips_vgg}
