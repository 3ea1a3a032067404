"""Run-mode helpers of backbone plugins (fancy123.backbones.upstream): weights from a folder or
the Hugging Face cache layout, never a download unless allowed; the upstream code from a
configurable folder; the hub offline while the upstream code runs."""
import os
import sys

import pytest

from fancy123.backbones.upstream import (OFFLINE_VARS, cached_snapshot, find_weights, hf_cache_dir, hub_access,
                                         import_upstream)
from fancy123.state import InputError

FILES = ("config.yaml", "model.ckpt")


def test_weights_from_a_folder_the_cache_or_nowhere(tmp_path, monkeypatch):
    cache = tmp_path / "hub"
    monkeypatch.setenv("HF_HUB_CACHE", str(cache))
    assert hf_cache_dir() == cache
    with pytest.raises(InputError, match=r"^Tool weights not found: put config\.yaml, model\.ckpt from "
                                         r"https://huggingface\.co/org/model in a folder") as err:
        find_weights(None, "org/model", FILES, "Tool", allow_download=False)
    assert "\n" not in str(err.value) and str(cache) in str(err.value)
    assert find_weights(None, "org/model", FILES, "Tool", allow_download=True) == "org/model"  # upstream fetches
    snap = cache / "models--org--model" / "snapshots" / "abc123"
    snap.mkdir(parents=True)
    (snap / "config.yaml").write_text("")
    assert cached_snapshot("org/model", FILES) is None  # incomplete
    (snap / "model.ckpt").write_bytes(b"")
    assert find_weights(None, "org/model", FILES, "Tool", allow_download=False) == str(snap)
    local = tmp_path / "local"
    local.mkdir()
    with pytest.raises(InputError, match=r"local lacks config\.yaml, model\.ckpt; Tool needs"):
        find_weights(str(local), "org/model", FILES, "Tool", allow_download=True)
    with pytest.raises(InputError, match="is not a folder"):
        find_weights(str(tmp_path / "missing"), "org/model", FILES, "Tool", allow_download=False)
    for f in FILES:
        (local / f).write_text("")
    assert find_weights(str(local), "org/model", FILES, "Tool", allow_download=False) == str(local)


def test_upstream_code_from_its_folder(tmp_path):
    with pytest.raises(InputError, match=r"^Tool run mode needs the upstream code: clone it, then set "
                                         r"backbone\.package_path=<its folder> \(cannot import b2tool_pkg\.core"):
        import_upstream("b2tool_pkg.core", str(tmp_path), "Tool", "clone it")
    with pytest.raises(InputError, match="is not a folder"):
        import_upstream("b2tool_pkg.core", str(tmp_path / "nope"), "Tool", "clone it")
    (tmp_path / "b2tool_pkg").mkdir()
    (tmp_path / "b2tool_pkg" / "__init__.py").write_text("")
    (tmp_path / "b2tool_pkg" / "core.py").write_text("ANSWER = 42\n")
    try:
        assert import_upstream("b2tool_pkg.core", str(tmp_path), "Tool", "clone it").ANSWER == 42
    finally:
        for name in [m for m in sys.modules if m.split(".")[0] == "b2tool_pkg"]:
            del sys.modules[name]
        sys.path.remove(str(tmp_path))


def test_hub_offline_inside_and_restored_after(monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "0")
    monkeypatch.delenv("TRANSFORMERS_OFFLINE", raising=False)
    with hub_access(allow_download=False):
        assert all(os.environ[k] == "1" for k in OFFLINE_VARS)
    assert os.environ["HF_HUB_OFFLINE"] == "0" and "TRANSFORMERS_OFFLINE" not in os.environ
    with hub_access(allow_download=True):
        assert os.environ["HF_HUB_OFFLINE"] == "0"
