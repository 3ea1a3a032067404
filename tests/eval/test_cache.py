"""The evaluation cache: an unchanged re-run reuses an object's rows; a change to anything a
row depends on (config, data, object files, code version, metric weights) recomputes it;
shards and resumed runs share rows. Dataset metrics (FID) are pooled over all objects, with
a tiny TorchScript network in the place of the Inception file. Real runs of the simulated
backbone at a small size, in process."""
import csv
import json
import os
import shutil

import numpy as np
import pytest
import torch
from PIL import Image

from fancy123 import hookimpl
from fancy123.api import compose
from fancy123.eval import cache, runner
from fancy123.metrics.optional import INCEPTION_FILE, fid_from_features
from fancy123.paths import EXAMPLE_OBJECT
from fancy123.registry import build_registry, get_plugin_manager

SMALL = {"eval": "fast", "eval.res": 48, "eval.samples": 2000, "input_res": 96, "backbone.view_res": 64,
         "backbone.remesh_faces": 2000, "progress": False}


def _cfg(root, enhancers=(), **settings):
    return compose(config_name="eval_config", enhancers=list(enhancers), **{**SMALL, "data.root": str(root), **settings})


@pytest.fixture
def computed(monkeypatch):
    """The names of the objects each ``evaluate`` call computed (the real evaluate_object runs)."""
    calls: list[str] = []
    real = runner.evaluate_object

    def counting(cfg, name, *args, **kwargs):
        calls.append(name)
        return real(cfg, name, *args, **kwargs)

    monkeypatch.setattr(runner, "evaluate_object", counting)

    def run(cfg, run_dir):
        calls.clear()
        summary = runner.evaluate(cfg, run_dir)
        return sorted(calls), summary
    return run


@pytest.fixture
def lion_root(tmp_path):
    root = tmp_path / "data"
    shutil.copytree(EXAMPLE_OBJECT, root / "lion")
    return root


def _recolour_one_texel(texture):
    img = np.array(Image.open(texture).convert("RGB"))
    img[0, 0] = 255 - img[0, 0]
    Image.fromarray(img).save(texture)


def test_each_dependency_of_a_row_recomputes_it(tmp_path, lion_root, computed, weights_dir, monkeypatch):
    weights = tmp_path / "weights"  # a copy of the LPIPS weights whose file can change
    weights.mkdir()
    shutil.copy(weights_dir / "lpips_alex.pth", weights / "lpips_alex.pth")
    monkeypatch.setenv("FANCY123_WEIGHTS_DIR", str(weights))
    run = tmp_path / "run"
    cfg = _cfg(lion_root)
    assert computed(cfg, run)[0] == ["lion"]
    assert computed(cfg, run)[0] == []  # unchanged: reused
    stored = json.loads((run / "objects" / "lion" / "result.json").read_text())
    assert set(stored["key_parts"]) == {"config", "code", "weights", "object"}

    # the config, a setting of data included
    assert computed(_cfg(lion_root, **{"backbone.blur": 0.03}), run)[0] == ["lion"]
    assert computed(cfg, run)[0] == ["lion"]
    other_root = tmp_path / "elsewhere"
    shutil.copytree(lion_root, other_root)
    assert computed(_cfg(other_root), run)[0] == ["lion"]
    assert computed(cfg, run)[0] == ["lion"]

    # the object's files: new bytes recompute, a touch that keeps them does not
    texture = lion_root / "lion" / "texture.png"
    os.utime(texture, (1e9, 1e9))
    assert computed(cfg, run)[0] == []
    _recolour_one_texel(texture)
    assert computed(cfg, run)[0] == ["lion"]
    assert computed(cfg, run)[0] == []

    # the code version
    monkeypatch.setattr(cache, "code_version", lambda: "0.1.0+another-source")
    assert computed(cfg, run)[0] == ["lion"]
    assert computed(cfg, run)[0] == []

    # the metrics' weight files
    stat = (weights / "lpips_alex.pth").stat()
    os.utime(weights / "lpips_alex.pth", ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    assert computed(cfg, run)[0] == ["lion"]
    assert computed(cfg, run)[0] == []

    # a damaged result.json is computed again, not a crash
    (run / "objects" / "lion" / "result.json").write_text('{"key": ')
    assert computed(cfg, run)[0] == ["lion"]

    # a run directory inside the data it reads is refused
    with pytest.raises(runner.InputError, match="lies inside data.root"):
        runner.evaluate(cfg, lion_root / "lion" / "eval")


def test_a_plugins_whole_package_and_the_pictures_camera_are_in_the_key(tmp_path):
    """A plugin's importer module (not only the file that defines the registered function) and
    import mode's inputs.json (the input camera) are part of the key."""
    import fancy123_example
    files, folder = cache._package_files(fancy123_example.sharpen, __import__("pathlib").Path(fancy123_example.__file__))
    assert folder.name == "fancy123_example" and any(p.suffix == ".yaml" for p in files)
    meta = tmp_path / "inputs.json"
    meta.write_text('{"azimuth": -30}')
    pic = tmp_path / "lion.png"
    pic.write_bytes(b"png")
    before = cache.outputs_digest("lion", tmp_path, [], pic, meta)
    meta.write_text('{"azimuth": -10}')
    assert cache.outputs_digest("lion", tmp_path, [], pic, meta) != before


def test_grid_views_follow_the_protocol():
    from fancy123.eval.config import EvalConfig
    assert runner.grid_views(EvalConfig()) == [(0, "el0 az0"), (11, "el15 az135")]
    assert runner.grid_views(EvalConfig(elevations=[0.0], num_azimuths=4)) == [(0, "el0 az0"), (2, "el0 az180")]


def test_shards_and_resumed_runs_share_rows(tmp_path, computed):
    root = tmp_path / "data"
    for name in ("a", "b"):
        shutil.copytree(EXAMPLE_OBJECT, root / name)
    run = tmp_path / "run"
    metrics = {"eval.metrics": ["psnr", "cd"]}
    assert computed(_cfg(root, **metrics, **{"data.num_shards": 2, "data.shard": 1}), run)[0] == ["b"]
    assert computed(_cfg(root, **metrics, **{"data.names": ["a"]}), run)[0] == ["a"]
    names, summary = computed(_cfg(root, **metrics), run)
    assert names == [] and summary["objects"] == 2
    assert [r["object"] for r in csv.DictReader(open(run / "per_object.csv"))] == ["a", "b"]


def extent_ratio(pred, target):
    """A plugin's geometry metric: the ratio of the bounding-box diagonals."""
    diag = lambda m: float((m.vertices.max(0).values - m.vertices.min(0).values).norm())  # noqa: E731
    return diag(pred) / diag(target)


extent_ratio.kind = "geometry"


class _ExtentPlugin:
    @hookimpl
    def fancy123_register_metrics(self, register):
        register("extent_ratio", extent_ratio, "bounding-box diagonal ratio")


def test_a_plugin_geometry_metric_is_a_column_and_a_summary_key(tmp_path, lion_root):
    pm = get_plugin_manager()
    pm.register(_ExtentPlugin(), name="extent-plugin")
    try:
        cfg = _cfg(lion_root, **{"eval.metrics": ["psnr", "extent_ratio", "normal_err"]})
        summary = runner.evaluate(cfg, tmp_path / "run")
        # the plugin's source file is part of the key; built-ins are in the code version
        sources = cache.plugin_sources(cfg, build_registry(), ["psnr", "extent_ratio"])
    finally:
        pm.unregister(name="extent-plugin")
    row = next(csv.DictReader(open(tmp_path / "run" / "per_object.csv")))
    ratio = float(row["extent_ratio"])
    assert 0.8 < ratio < 1.2 and ratio != 1.0  # the backbone's re-meshed, distorted mesh
    assert summary["stages"]["backbone"]["extent_ratio"] == pytest.approx(ratio)
    assert summary["stages"]["backbone"]["normal_err"] > 0
    assert "extent_ratio" in (tmp_path / "run" / "summary.md").read_text()
    assert list(sources) == ["metric/extent_ratio"]


class TinyFeatures(torch.nn.Module):
    """Stands in for the Inception file: the same call (uint8 NCHW, ``return_features``),
    8 features (a strided convolution, then spatial means)."""

    def __init__(self):
        super().__init__()
        self.conv = torch.nn.Conv2d(3, 8, 5, stride=4)
        torch.nn.init.normal_(self.conv.weight, generator=torch.Generator().manual_seed(0))

    def forward(self, x: torch.Tensor, return_features: bool = False) -> torch.Tensor:
        return torch.relu(self.conv(x.float() / 255)).mean(dim=(2, 3))


def test_fid_is_one_statistic_of_the_whole_set(tmp_path, computed, monkeypatch):
    weights = tmp_path / "weights"
    weights.mkdir()
    torch.jit.script(TinyFeatures()).save(str(weights / INCEPTION_FILE))
    monkeypatch.setenv("FANCY123_WEIGHTS_DIR", str(weights))
    root = tmp_path / "data"
    shutil.copytree(EXAMPLE_OBJECT, root / "lion")
    shutil.copytree(EXAMPLE_OBJECT, root / "inverted")
    texture = root / "inverted" / "texture.png"
    Image.fromarray(255 - np.array(Image.open(texture).convert("RGB"))).save(texture)
    run = tmp_path / "run"
    cfg = _cfg(root, enhancers=["unproject"], **{"eval.metrics": ["psnr", "fid"]})
    names, summary = computed(cfg, run)
    assert names == ["inverted", "lion"]
    feats = {n: np.load(run / "objects" / n / "features.npz") for n in names}
    for stage in ("backbone", "unproject"):
        pooled = fid_from_features(np.concatenate([feats[n][f"fid/{stage}"] for n in names]),
                                   np.concatenate([feats[n]["fid/gt"] for n in names]))
        per_object = np.mean([fid_from_features(feats[n][f"fid/{stage}"], feats[n]["fid/gt"]) for n in names])
        assert summary["stages"][stage]["fid"] == pytest.approx(pooled, rel=1e-9)
        assert abs(pooled - per_object) > 1e-3 * per_object  # not the mean of per-object values
        assert feats["lion"][f"fid/{stage}"].shape == (24, 8)
    assert "fid" not in next(csv.DictReader(open(run / "per_object.csv")))  # a set statistic has no row
    # resumed: the set statistic comes back from the stored features
    names, again = computed(cfg, run)
    assert names == [] and again["stages"]["unproject"]["fid"] == summary["stages"]["unproject"]["fid"]
    # a changed network file is a changed key
    os.utime(weights / INCEPTION_FILE, ns=(0, 10**18))
    assert computed(cfg, run)[0] == ["inverted", "lion"]


def test_missing_fid_weights_stop_before_any_object(tmp_path, lion_root, computed, monkeypatch):
    monkeypatch.setenv("FANCY123_WEIGHTS_DIR", str(tmp_path))
    with pytest.raises(FileNotFoundError, match=f"weights not found: put {INCEPTION_FILE}"):
        computed(_cfg(lion_root, **{"eval.metrics": ["psnr", "fid"]}), tmp_path / "run")
    assert not (tmp_path / "run" / "objects").exists()
