"""The views file (fancy123.backbones.views_file) that backbone plugins write and read for tools
that save no multiview images: round trip, cameras aimed at a centre, and one-line refusals."""
import json

import pytest
import torch

from fancy123 import paths
from fancy123.backbones.views_file import VIEWS_JSON, VIEWS_PNG, has_views, read_views, write_views
from fancy123.cameras import Cameras
from fancy123.io import load_gso_object
from fancy123.metrics.image import psnr, silhouette_iou
from fancy123.render import render_rgba
from fancy123.state import InputError

AZ = [0.0, 90.0, 180.0, 270.0]


@pytest.fixture(scope="module")
def lion():
    return load_gso_object(paths.EXAMPLE_OBJECT, radius=0.6)


def test_round_trip_rgb_and_rgba(tmp_path, lion):
    cams = Cameras.from_orbit([10.0] * 4, AZ, 2.0, 64, fov_y_deg=40.0)
    with torch.no_grad():
        tiles = render_rgba(lion, cams)
    write_views(tmp_path / "rgb", tiles[..., :3], [10.0] * 4, AZ, 2.0, fov_y_deg=40.0, source="test")
    write_views(tmp_path / "rgba", tiles, [10.0] * 4, AZ, 2.0, fov_y_deg=40.0, source="test")
    assert has_views(tmp_path / "rgb") and not has_views(tmp_path)
    for sub in ("rgb", "rgba"):
        views = read_views(tmp_path / sub, "Tool")
        assert views.images.shape == (4, 64, 64, 4)
        assert torch.allclose(views.cameras.world_to_cam, cams.world_to_cam, atol=1e-6)
        assert silhouette_iou(views.alpha, tiles[..., 3]) > 0.98
        assert psnr(views.rgb, tiles[..., :3]) > 40


def test_cameras_look_at_the_centre(tmp_path, lion):
    """An orthographic view file aimed at ``center`` sees the mesh moved by ``center`` where the
    cameras at the origin saw it unmoved."""
    centre = torch.tensor([0.2, -0.1, 0.15])
    cams = Cameras.from_orbit([0.0] * 4, AZ, 1.5, 64, ortho_extent=0.8)
    with torch.no_grad():
        tiles = render_rgba(lion, cams)
    write_views(tmp_path, tiles, [0.0] * 4, AZ, 1.5, ortho_extent=0.8, center=centre.tolist(), source="test")
    views = read_views(tmp_path, "Tool")
    moved = lion.with_(vertices=lion.vertices + centre)
    with torch.no_grad():
        again = render_rgba(moved, views.cameras)
    assert silhouette_iou(again[..., 3], views.alpha) > 0.98


def test_refusals_are_one_line(tmp_path, lion):
    with pytest.raises(InputError, match=r"fancy123_views\.png: not found; Tool saves no multiview images") as err:
        read_views(tmp_path, "Tool")
    assert "\n" not in str(err.value)
    with torch.no_grad():
        tiles = render_rgba(lion, Cameras.from_orbit([0.0] * 2, AZ[:2], 2.0, 32, fov_y_deg=40.0))
    write_views(tmp_path, tiles, [0.0] * 2, AZ[:2], 2.0, fov_y_deg=40.0)
    meta = json.loads((tmp_path / VIEWS_JSON).read_text())

    def broken(**change):
        (tmp_path / VIEWS_JSON).write_text(json.dumps({**meta, **change}))
        with pytest.raises(InputError) as e:
            read_views(tmp_path, "Tool")
        assert "\n" not in str(e.value) and VIEWS_JSON in str(e.value)
        return str(e.value)

    assert "'azimuths' must have 2 entries" in broken(azimuths=[0.0])
    assert "exactly one of 'fov_y_deg'" in broken(ortho_extent=1.0)
    assert "'distance' must be a positive number" in broken(distance=-1)
    assert "not a fancy123 views file" in broken(format="other")
    assert "version 7" in broken(version=7)
    assert "'background' must be an RGB colour in [0, 1]" in broken(background=[300, 1, 1])
    (tmp_path / VIEWS_JSON).write_text("{")
    with pytest.raises(InputError, match="not a readable JSON file"):
        read_views(tmp_path, "Tool")
    (tmp_path / VIEWS_JSON).write_text(json.dumps({**meta, "elevations": [0.0] * 3, "azimuths": [0.0] * 3}))
    with pytest.raises(InputError, match=r"expects 1 rows x 3 columns of square tiles \(width 3/1 of the height\)"):
        read_views(tmp_path, "Tool")  # the PNG holds 2 tiles
    assert (tmp_path / VIEWS_PNG).is_file()
    # half a views file is refused, not taken for "no views"
    assert has_views(tmp_path)
    (tmp_path / VIEWS_JSON).unlink()
    with pytest.raises(InputError, match=r"fancy123_views\.json: not found beside fancy123_views\.png"):
        has_views(tmp_path)
    (tmp_path / VIEWS_PNG).unlink()
    assert not has_views(tmp_path)
