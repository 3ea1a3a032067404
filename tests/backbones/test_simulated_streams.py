"""Independent defect streams through the public entry point: changing the MV warp leaves the
backbone's mesh file byte-identical (so a warp sweep compares the same initial mesh)."""
import fancy123

SMALL = {"backbone.remesh_faces": 3000, "backbone.view_res": 64}


def _backbone_run(tmp_path, name, **settings):
    out = tmp_path / name
    result = fancy123.run("simulated", [], out_dir=out, input_res=64, progress=False, device="cpu",
                          output={"report": False}, **{**SMALL, **settings})
    return result, (out / "stages" / "00_backbone.glb").read_bytes()


def test_mv_warp_changes_the_views_but_not_a_byte_of_the_backbone_mesh(tmp_path):
    base, glb = _backbone_run(tmp_path, "warp3", **{"backbone.mv_warp_px": 3.0})
    for px in (0.0, 6.0):
        other, other_glb = _backbone_run(tmp_path, f"warp{px:g}", **{"backbone.mv_warp_px": px})
        assert other_glb == glb, px
        assert not (other.state.views.images == base.state.views.images).all(), px
    # the file does hold the mesh: a shape defect changes it
    _, bent = _backbone_run(tmp_path, "distort", **{"backbone.distort": 0.1})
    assert bent != glb
