"""FID maths on synthetic features; FID/CLIP weight lookup and its errors."""
import numpy as np
import pytest
import torch

from fancy123.metrics import optional
from fancy123.metrics.optional import (clip_similarity, fid, fid_from_features, fit_gaussian, frechet_distance,
                                       inception_features)


def test_frechet_closed_forms():
    mu1, mu2 = np.array([0.0, 1.0, 2.0]), np.array([1.0, -1.0, 2.0])
    eye = np.eye(3)
    assert frechet_distance(mu1, eye, mu2, eye) == pytest.approx(5.0)  # |dmu|^2 only
    d1, d2 = np.array([1.0, 4.0, 9.0]), np.array([4.0, 1.0, 9.0])
    # diagonal covariances: sum (sqrt(a) - sqrt(b))^2 = 1 + 1 + 0
    assert frechet_distance(mu1, np.diag(d1), mu1, np.diag(d2)) == pytest.approx(2.0)
    # rotation-invariant: rotate both Gaussians by the same orthogonal matrix
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    a = frechet_distance(q @ mu1, q @ np.diag(d1) @ q.T, q @ mu2, q @ np.diag(d2) @ q.T)
    assert a == pytest.approx(frechet_distance(mu1, np.diag(d1), mu2, np.diag(d2)))
    assert frechet_distance(mu1, np.diag(d1), mu2, np.diag(d2)) == pytest.approx(5.0 + 2.0)


def test_fid_from_sampled_features_matches_the_true_gaussians():
    rng = np.random.default_rng(1)
    d = 8
    a = rng.normal(size=(d, d))
    cov = a @ a.T / d + np.eye(d)
    x = rng.multivariate_normal(np.zeros(d), cov, size=20_000)
    y = rng.multivariate_normal(np.full(d, 0.5), 2.0 * cov, size=20_000)
    truth = frechet_distance(np.zeros(d), cov, np.full(d, 0.5), 2.0 * cov)
    assert fid_from_features(x, y) == pytest.approx(truth, rel=0.03)
    assert fid_from_features(x, x) == pytest.approx(0.0, abs=1e-6)
    assert fid_from_features(x, y) == pytest.approx(fid_from_features(y, x), rel=1e-6)
    mu, sigma = fit_gaussian(torch.from_numpy(x))
    assert mu.shape == (d,) and sigma.shape == (d, d)
    assert np.allclose(sigma, cov, atol=0.1)


def test_fid_with_fewer_samples_than_dimensions_is_finite():
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(10, 64)), rng.normal(size=(10, 64)) + 1.0
    v = fid_from_features(x, y)
    assert np.isfinite(v) and v > 60  # |dmu|^2 alone is ~64


def test_errors_name_the_file_and_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("FANCY123_WEIGHTS_DIR", str(tmp_path))
    imgs = torch.rand(2, 32, 32, 3)
    with pytest.raises(FileNotFoundError, match=rf"weights not found: put inception-2015-12-05.pt .* at {tmp_path} "
                                                r"\(or set FANCY123_WEIGHTS_DIR\)"):
        fid(imgs, imgs)
    with pytest.raises(FileNotFoundError, match=rf"weights not found: put .*clip.* at {tmp_path}"):
        clip_similarity(imgs, imgs)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        fid(imgs, imgs, weights_path=tmp_path / "missing.pt")
    (tmp_path / optional.PYTORCH_FID_FILE).write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="needs torchvision"):
        fid(imgs, imgs)


class _TinyDetector(torch.nn.Module):
    """Stands in for the TorchScript Inception file's calling convention (uint8 NCHW in,
    ``return_features=True`` -> (N, D) features): a real scripted network saved to disk."""

    def forward(self, x: torch.Tensor, return_features: bool = False) -> torch.Tensor:
        x = x.float() / 255.0
        return torch.cat([x.mean((2, 3)), x.std((2, 3))], 1)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # torch.jit is deprecated upstream
def test_fid_runs_a_torchscript_extractor(tmp_path):
    path = tmp_path / "inception-2015-12-05.pt"
    torch.jit.script(_TinyDetector()).save(str(path))
    g = torch.Generator().manual_seed(0)
    a = torch.rand(40, 16, 16, 3, generator=g)
    b = (torch.rand(40, 16, 16, 3, generator=g) * 0.5)
    feats = inception_features(a, path)
    assert feats.shape == (40, 6) and feats.dtype == torch.float32
    assert fid(a, a, path) == pytest.approx(0.0, abs=1e-6)
    assert fid(a, b, path) > 0.01


def test_metric_registry():
    assert set(optional.METRICS) == {"fid", "clip"}
    # FID is a statistic of the whole image set: per-object features, pooled by evaluation
    assert optional.METRICS["fid"].kind == "dataset" and optional.METRICS["clip"].kind == "image"
    assert optional.METRICS["fid"].features is optional.inception_features
    assert optional.METRICS["fid"].from_features is optional.fid_from_features


def test_package_registry_has_every_metric_with_a_kind():
    from fancy123 import metrics
    assert set(metrics.METRICS) == {"psnr", "ssim", "silhouette_iou", "lpips", "lpips_vgg", "cd", "fscore",
                                    "normal_err", "fid", "clip"}
    assert {name: f.kind for name, f in metrics.METRICS.items() if f.kind == "geometry"}.keys() == {"cd", "fscore"}


def test_registered_builtins_declare_the_kind_of_the_function_they_call():
    from fancy123 import metrics
    from fancy123.registry import build_registry
    reg = build_registry()
    for name in ("psnr", "ssim", "lpips", "cd", "fscore", "normal_err", "fid", "clip"):
        comp = reg.get("metric", name)
        assert comp.obj.kind == metrics.METRICS[name].kind, name
    assert reg.get("metric", "cd").obj.sampled and not getattr(reg.get("metric", "psnr").obj, "sampled", False)
