"""LPIPS: the LPIPS authors' known answers, sanity, gradients, weight lookup and its errors."""
import kornia
import numpy as np
import pytest
import torch
from PIL import Image

from fancy123.io import load_gso_object
from fancy123.metrics import lpips as lp
from fancy123.metrics.lpips import LPIPS, get_lpips, lpips_metric

KNOWN = {"alex": (0.722, 0.138), "vgg": (0.569, 0.422)}


def load_png(path):
    """(1, 3, H, W) in [-1, 1]."""
    arr = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 127.5 - 1
    return torch.from_numpy(arr).permute(2, 0, 1)[None]


@pytest.fixture(scope="module")
def ref_pair(weights_dir):
    return [load_png(weights_dir / f"{n}.png") for n in ("ex_ref", "ex_p0", "ex_p1")]


@pytest.mark.parametrize("net", ["alex", "vgg"])
def test_known_answers(weights_dir, ref_pair, net):
    model = get_lpips(net)
    ref, p0, p1 = ref_pair
    d = model(torch.cat([ref, ref]), torch.cat([p0, p1]))
    assert d.shape == (2,)
    assert round(float(d[0]), 3) == KNOWN[net][0]
    assert round(float(d[1]), 3) == KNOWN[net][1]


@pytest.mark.parametrize("net", ["alex", "vgg"])
def test_identical_zero_blur_worse(weights_dir, example_object, net):
    tex = load_gso_object(example_object).texture.float()[None]  # (1, 256, 256, 3)
    views = torch.cat([tex, tex.flip(2)])
    assert lpips_metric(views, views, net) < 1e-6
    blurred = kornia.filters.gaussian_blur2d(views.permute(0, 3, 1, 2), (13, 13), (2.0, 2.0)).permute(0, 2, 3, 1)
    more = kornia.filters.gaussian_blur2d(views.permute(0, 3, 1, 2), (13, 13), (4.0, 4.0)).permute(0, 2, 3, 1)
    assert 0.05 < lpips_metric(blurred, views, net) < lpips_metric(more, views, net)


def test_differentiable_wrt_inputs(weights_dir, ref_pair):
    model = get_lpips("alex")
    ref, p0, _ = ref_pair
    x = p0.clone().requires_grad_(True)
    model(x, ref).sum().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    assert not any(p.requires_grad for p in model.parameters())
    # one gradient step on the input lowers the distance
    with torch.no_grad():
        d0 = float(model(x, ref))
        d1 = float(model(x - 50.0 * x.grad, ref))
    assert d1 < d0


def test_cache_per_net_and_path(weights_dir):
    assert get_lpips("alex") is get_lpips("alex")
    assert get_lpips("alex", weights_dir / "lpips_alex.pth") is get_lpips("alex")
    assert get_lpips("vgg") is not get_lpips("alex")


def test_missing_weights_say_where(tmp_path, monkeypatch):
    monkeypatch.setenv("FANCY123_WEIGHTS_DIR", str(tmp_path))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(lp, "_lpips_package_dir", lambda: None)
    with pytest.raises(FileNotFoundError, match=r"LPIPS weights not found: put lpips_vgg.pth in .*FANCY123_WEIGHTS_DIR"):
        LPIPS("vgg")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        LPIPS("alex", tmp_path / "nope.pth")
    with pytest.raises(ValueError, match="unknown LPIPS net"):
        LPIPS("squeeze")


def test_wrong_state_dict_is_explained(weights_dir, tmp_path):
    sd = torch.load(weights_dir / "lpips_alex.pth", weights_only=True)
    sd["lin2.weight"] = sd["lin2.weight"][:, :10]
    del sd["conv4.bias"]
    sd["extra"] = torch.zeros(1)
    bad = tmp_path / "bad.pth"
    torch.save(sd, bad)
    with pytest.raises(ValueError, match=r"missing \['conv4.bias'\].*unexpected \['extra'\].*lin2.weight: \(1, 10, 1, 1\)"):
        LPIPS("alex", bad)
    with pytest.raises(ValueError, match="not an LPIPS-vgg network"):
        LPIPS("vgg", weights_dir / "lpips_alex.pth")


def test_converts_torchvision_backbone_and_lpips_heads(weights_dir, ref_pair, tmp_path, monkeypatch):
    """Lay out the same weights as torchvision's AlexNet checkpoint + the lpips package's head
    file, point the lookup there (no weights dir) and check the known answer again."""
    sd = torch.load(weights_dir / "lpips_alex.pth", weights_only=True)
    tv = {}
    for i, idx in enumerate((0, 3, 6, 8, 10)):
        tv[f"features.{idx}.weight"] = sd[f"conv{i}.weight"]
        tv[f"features.{idx}.bias"] = sd[f"conv{i}.bias"]
    tv["classifier.1.weight"] = torch.zeros(4, 9216)  # ignored
    hub = tmp_path / "torch" / "hub" / "checkpoints"
    hub.mkdir(parents=True)
    torch.save(tv, hub / "alexnet-owt-7be5be79.pth")
    pkg = tmp_path / "site" / "lpips"
    (pkg / "weights" / "v0.1").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    torch.save({f"lin{j}.model.1.weight": sd[f"lin{j}.weight"] for j in range(5)}, pkg / "weights" / "v0.1" / "alex.pth")

    monkeypatch.setenv("FANCY123_WEIGHTS_DIR", str(tmp_path / "empty"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    src = lp.resolve_weights("alex")
    assert src == (hub / "alexnet-owt-7be5be79.pth", pkg / "weights" / "v0.1" / "alex.pth")
    ref, p0, p1 = ref_pair
    model = LPIPS("alex")
    assert round(float(model(ref, p0)), 3) == 0.722
    assert round(float(model(ref, p1)), 3) == 0.138


def test_metric_registry():
    assert set(lp.METRICS) == {"lpips", "lpips_vgg"}
    assert all(f.kind == "image" for f in lp.METRICS.values())
