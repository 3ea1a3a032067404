"""Writes a run's files through the lifecycle hooks: each stage's mesh, the final mesh,
``report.png`` and ``turntable.gif``. ``output.frame=backbone`` writes the final mesh (only it) through
``State.backbone_frame``, back in the backbone's own file frame and scale. Every file is written atomically, so a crash leaves no complete-looking mesh;
the pipeline's run directory (:class:`fancy123.io.rundir.RunDir`) lists them in its manifest
and refuses any that would replace an input."""
from __future__ import annotations

import logging

from ..hookspecs import hookimpl

log = logging.getLogger(__name__)


@hookimpl
def fancy123_after_stage(stage, index, state, record, ctx):
    if ctx.out_dir is None or not ctx.output.stages:
        return
    from ..io.mesh import save_mesh
    save_mesh(record.mesh, ctx.stage_path(stage, ".glb"))


@hookimpl
def fancy123_run_end(state, ctx):
    if ctx.out_dir is None:
        return
    from ..io.atomic import atomic_write
    from ..io.mesh import save_mesh
    mesh = state.mesh
    if ctx.output.frame == "backbone":  # only the final mesh; stages/ and the report stay in the project frame
        from ..backbones.mesh import to_file_frame
        mesh = to_file_frame(mesh, state.backbone_frame)
    path = save_mesh(mesh, ctx.out_dir / "mesh.glb")
    log.info("final mesh: %s%s", path, " (backbone frame)" if ctx.output.frame == "backbone" else "")
    if ctx.output.report:
        from ..report import make_report, save_report
        image = make_report(state, state.history, res=ctx.output.report_res, renderer=ctx.renderer)
        with atomic_write(ctx.out_dir / "report.png") as tmp:
            save_report(image, tmp)
        log.info("report: %s", ctx.out_dir / "report.png")
    if ctx.output.turntable and state.history:
        from ..turntable import make_turntable, save_gif
        frames = make_turntable(state, state.history, ctx.output.turntable_frames, ctx.output.report_res,
                                ctx.renderer)
        with atomic_write(ctx.out_dir / "turntable.gif") as tmp:
            save_gif(frames, tmp)
        log.info("turntable: %s", ctx.out_dir / "turntable.gif")


@hookimpl
def fancy123_run_start(cfg, ctx):
    if ctx.out_dir is None:
        return
    from omegaconf import OmegaConf

    from ..io.atomic import atomic_write
    with atomic_write(ctx.out_dir / "config.resolved.yaml") as tmp:
        tmp.write_text(OmegaConf.to_yaml(cfg, resolve=True))
