"""Every kind of bad input through the real CLI (one subprocess per kind): exit code 2, one line
on stderr that names the file or key, no traceback, no ``mesh.glb``.

The inputs are small (a 320-face sphere, 32 px MV tiles, a 64 px picture) so each run is the
interpreter's start-up plus a fraction of a second.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

TILE = 32  # MV tile side of the small instantmesh-layout grid (3 rows x 2 columns)
SMALL = {"backbone.remesh_faces": "2000", "backbone.view_res": "64", "input_res": "64", "progress": "false"}


def run_cli(run_dir: Path, overrides: dict[str, str], module: str = "fancy123.cli", env: dict | None = None,
            timeout: int = 300) -> subprocess.CompletedProcess:
    args = [sys.executable, "-m", module, f"hydra.run.dir={run_dir}"]
    args += [k if v is None else f"{k}={v}" for k, v in overrides.items()]
    full_env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    full_env.update(env or {})
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=full_env)


def assert_refused(out: subprocess.CompletedProcess, run_dir: Path, words: list[str], code: int = 2,
                   existing=()) -> None:
    lines = out.stderr.strip().splitlines()
    assert out.returncode == code, (out.returncode, out.stderr[-2000:])
    assert "Traceback" not in out.stderr + out.stdout, out.stderr[-2000:]
    assert len(lines) == 1, lines
    assert lines[0].startswith(("fancy123: error: ", "fancy123-eval: error: ")), lines
    assert all(w in lines[0] for w in words), (words, lines[0])
    if run_dir.is_dir():
        assert not set(run_dir.rglob("mesh.glb")) - set(existing), "a refused run wrote mesh.glb"


def sphere_obj(path: Path) -> Path:
    tm = trimesh.creation.icosphere(subdivisions=2)
    tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=np.tile([200, 120, 40, 255], (len(tm.vertices), 1)))
    tm.export(path)
    return path


def grid_png(path: Path, background=(255, 255, 255), disc=(180, 40, 40), empty_views=(), tile=TILE,
             alpha: bool = False) -> Path:
    """A 3 x 2 grid of tiles, each a disc on ``background`` (RGB) or on transparency."""
    yy, xx = np.mgrid[:tile, :tile]
    inside = (yy - tile / 2 + 0.5) ** 2 + (xx - tile / 2 + 0.5) ** 2 < (tile * 0.3) ** 2
    tiles = []
    for v in range(6):
        t = np.zeros((tile, tile, 4), np.uint8)
        t[..., :3] = background
        t[..., 3] = 0 if alpha else 255
        if v not in empty_views:
            t[inside, :3] = disc
            t[inside, 3] = 255
        tiles.append(t if alpha else t[..., :3])
    rows = [np.concatenate(tiles[2 * r:2 * r + 2], 1) for r in range(3)]
    Image.fromarray(np.concatenate(rows, 0)).save(path)
    return path


def picture(path: Path, size: int = 64, alpha: bool = True) -> Path:
    rgba = np.zeros((size, size, 4), np.uint8)
    rgba[size // 4:3 * size // 4, size // 4:3 * size // 4] = (200, 120, 40, 255)
    Image.fromarray(rgba if alpha else rgba[..., :3]).save(path)
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    return {"mesh": sphere_obj(d / "sphere.obj"), "views": grid_png(d / "grid.png"), "input": picture(d / "in.png"),
            "dir": d}


def mesh_args(inputs, **changes) -> dict[str, str]:
    args = {"backbone": "mesh", "backbone.mesh": str(inputs["mesh"]), "backbone.views": str(inputs["views"]),
            "input": str(inputs["input"]), "input_res": "64", "enhancers": "[]", "progress": "false",
            "output.report": "false", "output.turntable": "false"}
    args.update({k: str(v) for k, v in changes.items()})
    return args


def write(path: Path, data: str | bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    (path.write_bytes if isinstance(data, bytes) else path.write_text)(data)
    return path


# Each case: tmp (a fresh folder), run (the run dir), inputs -> (overrides, words of the error line[, env]).
CASES = {}


def case(name):
    def add(fn):
        CASES[name] = fn
        return fn
    return add


# --- config values (stop before the backbone) ---------------------------------------------------
for key, value, words in [
    ("enhancers.appearance.iterations", "-5", ["enhancers.appearance.iterations=-5: must be an integer >= 0"]),
    ("enhancers.appearance.grid", "abc", ["enhancers.appearance.grid=abc: must be an integer >= 2"]),
    ("enhancers.appearance.grid", "0", ["enhancers.appearance.grid=0: must be an integer >= 2"]),
    ("enhancers.appearance.lr", "inf", ["enhancers.appearance.lr=inf: must be a finite number > 0"]),
    ("enhancers.appearance.lr", "nan", ["enhancers.appearance.lr=nan: must be a finite number > 0"]),
    ("enhancers.appearance.lr", "-1", ["enhancers.appearance.lr=-1"]),
    ("enhancers.appearance.w_rgb", "nan", ["enhancers.appearance.w_rgb=nan"]),
    ("enhancers.appearance.opt_res", "-1", ["enhancers.appearance.opt_res=-1: must be an integer >= 0"]),
    ("enhancers.appearance.alpha_threshold", "2", ["enhancers.appearance.alpha_threshold=2"]),
    ("enhancers.appearance.gird", "3", ["enhancers.appearance.gird: unknown setting", "grid"]),
    ("enhancers.appearance.grid", "[1", ["enhancers.appearance.grid=[1"]),
    ("enhancers.fidelity.lr", "0", ["enhancers.fidelity.lr=0: must be a finite number > 0"]),
    ("seed", "abc", ["seed=abc: must be an integer"]),
    ("seed", "-1", ["seed=-1: must be an integer >= 0"]),
    ("device", "tpu", ["device=tpu: must be one of auto, cpu, cuda, cuda:N"]),
    ("input_res", "0", ["input_res=0: must be an integer >= 16"]),
    ("output.report_res", "0", ["output.report_res=0: must be an integer >= 16"]),
    ("output.stages", "abc", ["output.stages=abc: must be true or false"]),
    ("progress", "maybe", ["progress=maybe"]),
    ("backbone.distort", "0.7", ["backbone.distort=0.7"]),
    ("backbone.mv_warp_px", "-1", ["backbone.mv_warp_px=-1"]),
    ("backbone.convention", "nope", ["backbone.convention=nope: must be one of", "instantmesh"]),
    ("input_background_removal", "magic", ["input_background_removal=magic: must be one of rembg"]),
    ("input_res", "${nope}", ["nope"]),
    ("foo", "1", ["foo"]),
    ("enhancers", "[unproject,no_such_thing]", ["unknown enhancer 'no_such_thing'"]),
    ("backbone", "no_such_thing", ["unknown backbone 'no_such_thing'"]),
    ("renderer", "no_such_thing", ["unknown renderer 'no_such_thing'"]),
]:
    def _config_case(tmp, run, inputs, key=key, value=value, words=words):
        return {**SMALL, key: value}, words
    CASES[f"config:{key}={value}"] = _config_case


@case("config:device=cuda:7 without that device")
def _(tmp, run, inputs):
    if torch.cuda.device_count() > 7:
        pytest.skip("this machine has 8 CUDA devices")
    return {**SMALL, "device": "cuda:7"}, ["device=cuda:7"]


@case("config:backbone=mesh without backbone.mesh")
def _(tmp, run, inputs):
    return {"backbone": "mesh", "enhancers": "[]"}, ["backbone.mesh: not set"]


# --- paths and the run directory (checked before the backbone) -----------------------------------
@case("path:missing mesh")
def _(tmp, run, inputs):
    return mesh_args(inputs, **{"backbone.mesh": tmp / "nope.glb"}), ["backbone.mesh=", "nope.glb: file not found"]


@case("path:mesh of an unsupported format")
def _(tmp, run, inputs):
    return mesh_args(inputs, **{"backbone.mesh": write(tmp / "m.txt", "v 0 0 0\n")}), ["m.txt", "unsupported"]


@case("path:mesh is a folder")
def _(tmp, run, inputs):
    (tmp / "m.obj").mkdir()
    return mesh_args(inputs, **{"backbone.mesh": tmp / "m.obj"}), ["backbone.mesh=", "m.obj: is a folder"]


@case("path:missing input picture")
def _(tmp, run, inputs):
    return mesh_args(inputs, input=tmp / "nope.png"), ["input=", "nope.png: file not found"]


@case("path:input picture is a folder")
def _(tmp, run, inputs):
    (tmp / "pic").mkdir()
    return mesh_args(inputs, input=tmp / "pic"), ["input=", "pic: is a folder"]


@case("path:missing views")
def _(tmp, run, inputs):
    return mesh_args(inputs, **{"backbone.views": tmp / "nope.png"}), ["backbone.views=", "nope.png: file not found"]


@case("path:simulated object folder missing")
def _(tmp, run, inputs):
    return {**SMALL, "backbone.object": str(tmp / "no_object")}, ["backbone.object=", "no_object: folder not found"]


@case("rundir:is a file")
def _(tmp, run, inputs):
    write(run, "not a folder")
    return mesh_args(inputs), [str(run), "is a file"]


@case("rundir:cannot be created")
def _(tmp, run, inputs):
    return {**mesh_args(inputs), "hydra.run.dir": str(write(tmp / "afile", "x") / "run")}, ["afile", "is a file"]


@case("rundir:not writable")
def _(tmp, run, inputs):
    if os.geteuid() == 0:  # root writes anywhere but in kernel file systems
        return {**mesh_args(inputs), "hydra.run.dir": "/proc/fancy123-run"}, ["/proc/fancy123-run"]
    run.mkdir()
    run.chmod(0o500)
    return mesh_args(inputs), [str(run), "cannot write"]


@case("rundir:holds a file named stages")
def _(tmp, run, inputs):
    write(run / "stages", "a file")
    return mesh_args(inputs), [str(run / "stages"), "is a file"]


@case("rundir:holds a folder named mesh.glb")
def _(tmp, run, inputs):
    (run / "mesh.glb").mkdir(parents=True)
    return mesh_args(inputs), [str(run / "mesh.glb"), "is a directory"]


@case("rundir:views are this run dir's warped views")
def _(tmp, run, inputs):
    views = run / "stages" / "01_appearance_views.png"
    views.parent.mkdir(parents=True)
    views.write_bytes(inputs["views"].read_bytes())
    return mesh_args(inputs, **{"backbone.views": views}), [str(views), "input and an output"]


@case("rundir:mesh is this run dir's mesh.glb")
def _(tmp, run, inputs):
    run.mkdir()
    trimesh.load(inputs["mesh"]).export(run / "mesh.glb")
    return mesh_args(inputs, **{"backbone.mesh": run / "mesh.glb"}), [str(run / "mesh.glb"), "refusing to overwrite"]


@case("rundir:is the views folder")
def _(tmp, run, inputs):
    run.mkdir()
    for i in range(6):
        picture(run / f"{i}.png", TILE)
    return mesh_args(inputs, **{"backbone.views": run}), [str(run), "input folder"]


@case("rundir:holds the input picture")
def _(tmp, run, inputs):
    run.mkdir()
    return mesh_args(inputs, input=picture(run / "in.png")), [str(run), "holds an input"]


@case("rundir:holds the mesh's folder")
def _(tmp, run, inputs):
    (run / "meshes").mkdir(parents=True)
    mesh = run / "meshes" / "sphere.obj"
    mesh.write_bytes(inputs["mesh"].read_bytes())
    return mesh_args(inputs, **{"backbone.mesh": mesh}), [str(run), "holds an input"]


@case("rundir:input listed in the previous run's manifest")
def _(tmp, run, inputs):
    run.mkdir()
    pic = picture(run / "extra.png")
    write(run / "manifest.json", json.dumps({"outputs": ["extra.png"]}))
    return mesh_args(inputs, input=pic), [str(pic), "input and an output"]


@case("path:background model missing from rembg's cache")
def _(tmp, run, inputs):
    (tmp / "u2net").mkdir()
    return (mesh_args(inputs, input=picture(tmp / "rgb.png", alpha=False), input_background_removal="rembg"),
            ["u2net.onnx", "input_background_model"], {"U2NET_HOME": str(tmp / "u2net")})


@case("path:background model file missing")
def _(tmp, run, inputs):
    return (mesh_args(inputs, input_background_removal="rembg", input_background_model=tmp / "m.onnx"),
            ["input_background_model=", "m.onnx: file not found"])


# --- meshes --------------------------------------------------------------------------------------
TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


def mesh_case(name, filename, data, words):
    def _mesh_case(tmp, run, inputs):
        return mesh_args(inputs, **{"backbone.mesh": write(tmp / filename, data)}), [filename, *words]
    CASES[f"mesh:{name}"] = _mesh_case


mesh_case("corrupt OBJ text", "bad.obj", "v 0 0 0\nv 1 0\nf 1 2 7\nthis is not obj\n", [])
mesh_case("random bytes named .obj", "noise.obj", bytes(np.random.default_rng(0).integers(0, 256, 4000, np.uint8)),
          ["no triangle"])
mesh_case("zero-based indices", "zero.obj", TRI + "f 0 1 2\n", ["line 4", "one-based"])
mesh_case("cut short in a face line", "cut.obj", TRI + "v 1 1 0\nf 1 2 3\nf 2 4", ["line 6", "cut short"])
mesh_case("index out of range", "range.obj", TRI + "f 1 2 9\n", ["range"])
mesh_case("NaN vertex", "nan.obj", "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", ["NaN"])
mesh_case("coordinates beyond float32 products", "huge.obj", "v 0 0 0\nv 1e30 0 0\nv 0 1e30 0\nf 1 2 3\n",
          ["1e+30", "rescale"])
mesh_case("empty GLB", "empty.glb", b"", ["empty (0 bytes)"])
mesh_case("every face degenerate", "flat.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", ["zero area"])
mesh_case("empty OBJ", "empty.obj", "", [])
mesh_case("garbage GLB", "garbage.glb", b"\x00\x01 not a glb", ["cannot read mesh"])
mesh_case("points only (PLY)", "points.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
          "property float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n", ["no triang"])


@case("mesh:textured OBJ whose texture is garbage")
def _(tmp, run, inputs):
    write(tmp / "t.mtl", "newmtl m\nmap_Kd tex.png\n")
    write(tmp / "tex.png", b"this is no PNG")
    obj = write(tmp / "t.obj", "mtllib t.mtl\n" + TRI + "vt 0 0\nvt 1 0\nvt 0 1\nusemtl m\nf 1/1 2/2 3/3\n")
    return mesh_args(inputs, **{"backbone.mesh": obj}), ["tex.png", "texture of t.obj", "map_Kd"]


@case("mesh:UVs but no texture anywhere")
def _(tmp, run, inputs):
    write(tmp / "t.mtl", "newmtl m\nKd 1 1 1\n")
    obj = write(tmp / "t.obj", "mtllib t.mtl\n" + TRI + "vt 0 0\nvt 1 0\nvt 0 1\nusemtl m\nf 1/1 2/2 3/3\n")
    return mesh_args(inputs, **{"backbone.mesh": obj}), ["t.obj", "texture"]


# --- pictures and MV grids -----------------------------------------------------------------------
@case("image:picture without alpha")
def _(tmp, run, inputs):
    return mesh_args(inputs, input=picture(tmp / "rgb.png", alpha=False)), ["rgb.png", "no alpha channel"]


@case("image:picture fully transparent")
def _(tmp, run, inputs):
    path = tmp / "clear.png"
    Image.fromarray(np.zeros((64, 64, 4), np.uint8)).save(path)
    return mesh_args(inputs, input=path), ["clear.png", "alpha channel is empty"]


@case("image:picture is not an image")
def _(tmp, run, inputs):
    return mesh_args(inputs, input=write(tmp / "junk.png", b"junk")), ["junk.png", "cannot read image"]


def grid_case(name, words, **grid_kw):
    def _grid_case(tmp, run, inputs):
        return mesh_args(inputs, **{"backbone.views": grid_png(tmp / "views.png", **grid_kw)}), ["views.png", *words]
    CASES[f"grid:{name}"] = _grid_case


grid_case("fully transparent", ["have no foreground", "transparent"], alpha=True, empty_views=range(6))
grid_case("all white", ["have no foreground", "0, 1, 2, 3, 4, 5"], empty_views=range(6))
grid_case("one view empty", ["view(s) 4 of 6 have no foreground"], empty_views=(4,))
grid_case("black background", ["border", "not convention 'instantmesh'"], background=(0, 0, 0))
grid_case("1-px tiles", ["1 x 1 px", "smallest accepted is 16"], tile=1)
grid_case("8-px tiles", ["8 x 8 px"], tile=8)


@case("grid:wrong size")
def _(tmp, run, inputs):
    Image.fromarray(np.full((500, 640, 3), 255, np.uint8)).save(tmp / "grid.png")
    return mesh_args(inputs, **{"backbone.views": tmp / "grid.png"}), ["grid.png", "960 high"]


def view_folder(folder: Path, sizes, alphas=None) -> Path:
    folder.mkdir()
    for i, s in enumerate(sizes):
        picture(folder / f"{i}.png", s, alpha=True if alphas is None else alphas[i])
    return folder


@case("views:folder with the wrong count")
def _(tmp, run, inputs):
    return mesh_args(inputs, **{"backbone.views": view_folder(tmp / "v", [TILE] * 4)}), ["holds 4 view images"]


@case("views:folder with different sizes")
def _(tmp, run, inputs):
    return mesh_args(inputs, **{"backbone.views": view_folder(tmp / "v", [TILE] * 5 + [48])}), ["different sizes"]


@case("views:folder mixing RGBA and RGB")
def _(tmp, run, inputs):
    folder = view_folder(tmp / "v", [TILE] * 6, alphas=[True] * 5 + [False])
    return mesh_args(inputs, **{"backbone.views": folder}), ["alpha channel and some have none"]


@case("views:folder of non-square images")
def _(tmp, run, inputs):
    folder = tmp / "v"
    folder.mkdir()
    for i in range(6):
        rgba = np.zeros((TILE, 2 * TILE, 4), np.uint8)
        rgba[8:24, 8:40] = 200
        Image.fromarray(rgba).save(folder / f"{i}.png")
    return mesh_args(inputs, **{"backbone.views": folder}), ["must be square"]


@case("image:background model is no ONNX file")
def _(tmp, run, inputs):
    model = write(tmp / "u2net.onnx", b"not a model")
    return (mesh_args(inputs, input=picture(tmp / "rgb.png", alpha=False), input_background_removal="rembg",
                      input_background_model=model), ["u2net.onnx", "cannot load the background-removal model"])


# --- numbers that blow up, evaluation settings ---------------------------------------------------
@case("numeric:learning rate that overflows the fields")
def _(tmp, run, inputs):
    return (mesh_args(inputs, enhancers="[appearance]", **{"enhancers.appearance.lr": "3e37",
                                                           "enhancers.appearance.iterations": "20"}),
            ["enhancers.appearance: the loss is inf", "lower enhancers.appearance.lr"])


@case("eval:eval.res=0")
def _(tmp, run, inputs):
    return {"eval.res": "0"}, ["eval.res=0"], {}, "fancy123.eval.cli"


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_is_one_line(name, tmp_path, inputs):
    run = tmp_path / "run"
    made = CASES[name](tmp_path, run, inputs)
    overrides, words = made[0], made[1]
    env = made[2] if len(made) > 2 else None
    module = made[3] if len(made) > 3 else "fancy123.cli"
    run_dir = Path(overrides.pop("hydra.run.dir", run))
    existing = set(run_dir.rglob("*")) if run_dir.is_dir() else set()
    before = {p: p.read_bytes() for p in existing if p.is_file()}
    out = run_cli(run_dir, overrides, module=module, env=env)
    assert_refused(out, run_dir if run_dir.parts[1] != "proc" else tmp_path, words, existing=existing)
    for p, data in before.items():  # a refused run changes nothing it found
        assert p.exists() and p.read_bytes() == data, p


def test_there_are_at_least_sixty_kinds():
    assert len(CASES) >= 60, len(CASES)
