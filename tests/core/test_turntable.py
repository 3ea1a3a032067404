"""turntable.gif: the backbone's and the final mesh turning side by side, from real renders of
the bundled scan through the run's artifacts hook."""
import numpy as np
import pytest
import torch
from PIL import Image

import fancy123
from fancy123.conventions import get_convention
from fancy123.enhancers.camera_search.search import make_cameras
from fancy123.render import render_rgba
from fancy123.report import face_count
from fancy123.cameras import camera_azimuth, camera_elevation
from fancy123.turntable import make_turntable, save_gif, turntable_cameras

SMALL = {"backbone.remesh_faces": 2000, "backbone.view_res": 64, "input_res": 64, "progress": False}


@pytest.fixture(scope="module")
def run():
    return fancy123.run("simulated", ["unproject"], **SMALL)


def test_cameras_circle_the_vertical_axis_from_the_input_view(run):
    state = run.state
    conv = get_convention(state.convention)
    state.input_camera = conv.input_cameras(20.0, -30.0, res=64)
    cams = turntable_cameras(state, 6, 32)
    angles = [(camera_elevation(cams[i:i + 1]), camera_azimuth(cams[i:i + 1])) for i in range(6)]
    assert [round(e, 3) for e, _ in angles] == [20.0] * 6
    assert [round((a + 30 + 179) % 360 - 179, 3) for _, a in angles] == [0.0, 60.0, 120.0, 180.0, -120.0, -60.0]
    # frame 0 is the input camera itself, with a found scale and field of view
    found = make_cameras(conv, [20.0], [-30.0], 1.25, 40.0, 64)
    state.input_camera = found
    assert torch.allclose(turntable_cameras(state, 4, 64)[0:1].full_matrix, found.full_matrix, atol=1e-5)
    state.input_camera = None
    first = turntable_cameras(state, 3, 32)[0:1]
    assert (camera_elevation(first), camera_azimuth(first)) == pytest.approx((0.0, 0.0), abs=1e-4)


def test_frames_show_first_and_last_stage_side_by_side(run):
    state, records = run.state, run.history
    frames = make_turntable(state, records, frames=4, res=48)
    assert len(frames) == 4 and {f.size for f in frames} == {frames[0].size} and frames[0].size[0] == 96
    assert frames[0].size[1] > 48  # the tiles under their (wrapped) labels
    # frame 0 is the input view: each column is that stage's mesh rendered there
    cam = turntable_cameras(state, 4, 48)[0:1]
    first = np.asarray(frames[0])[-48:]
    for col, rec in enumerate((records[0], records[-1])):
        with torch.no_grad():
            want = render_rgba(rec.mesh, cam, background=(1, 1, 1))[0, ..., :3]
        want = (want.clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy()
        assert np.abs(first[:, col * 48:(col + 1) * 48].astype(int) - want).max() <= 1
    # the turn shows other sides: frame 2 (half a turn) differs from frame 0
    assert np.abs(np.asarray(frames[2], int) - np.asarray(frames[0], int)).mean() > 2
    assert make_turntable(state, records[:1], frames=2, res=32)[0].size[0] == 32
    with pytest.raises(ValueError):
        make_turntable(state, [], frames=2, res=32)


def test_face_counts_read_well_in_labels():
    assert [face_count(n) for n in (600, 1500, 1999, 54620)] == ["600", "1.5k", "2.0k", "54k"]


def test_gif_round_trips_and_loops(tmp_path, run):
    frames = make_turntable(run.state, run.history, frames=5, res=32)
    save_gif(frames, tmp_path / "t.gif", seconds=1.0)
    with Image.open(tmp_path / "t.gif") as im:
        assert im.n_frames == 5 and im.info["loop"] == 0 and im.info["duration"] == 200
        im.seek(3)
        assert np.abs(np.asarray(im.convert("RGB"), int) - np.asarray(frames[3], int)).mean() < 8  # palette


def test_a_run_writes_it_into_its_manifest_unless_turned_off(tmp_path):
    out = fancy123.run("simulated", ["unproject"], out_dir=tmp_path / "on", **SMALL,
                       output={"report": False, "turntable_frames": 3, "report_res": 32})
    gif = out.run_dir / "turntable.gif"
    with Image.open(gif) as im:
        assert im.n_frames == 3 and im.size[0] == 64
    assert "turntable.gif" in (out.run_dir / "manifest.json").read_text()
    assert not list(out.run_dir.glob(".*.part"))
    off = fancy123.run("simulated", ["unproject"], out_dir=tmp_path / "off", **SMALL, output={"turntable": False})
    assert not (off.run_dir / "turntable.gif").exists() and (off.run_dir / "report.png").exists()
