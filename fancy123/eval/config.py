"""Settings of ``fancy123-eval`` on top of the run's: the protocol (``eval.<key>``; presets in
the ``eval`` group, e.g. ``eval=fast``) and the objects (``data.<key>``)."""
from __future__ import annotations

from dataclasses import dataclass

from ..config import param, section
from ..enhancers.camera_search.config import CameraSearchConfig


@dataclass
class EvalConfig:
    """The paper's protocol: 24 views (3 elevations x 8 azimuths), white background."""

    res: int = param(512, "render size of each protocol view (pixels)", ge=16)
    elevations: list[float] = param([0, 15, 30], "elevations of the protocol views (degrees)", ge=-90, le=90)
    num_azimuths: int = param(8, "views per elevation, evenly spaced, azimuth 0 = the input view", ge=1)
    metrics: list[str] = param(["psnr", "ssim", "lpips", "cd", "fscore", "normal_err"],
                               "registered metrics to compute (`fancy123 plugins`); fid and clip need their weights")
    samples: int = param(100000, "surface points for Chamfer distance / F-score", ge=100)
    align: str = param("auto", "a backbone's real outputs (import mode): how the scan is moved into its frame, "
                               "input_camera (where an input-aligned backbone puts the input view), camera_search "
                               "(found on the imported mesh), or auto (input_camera when the convention is "
                               "input-aligned, else camera_search); then its bounding box is fitted to the mesh's",
                       choices=["auto", "input_camera", "camera_search"])
    align_search: CameraSearchConfig = section(CameraSearchConfig, "the search of eval.align=camera_search (the "
                                                                   "camera_search enhancer's settings and defaults)")


@dataclass
class DataConfig:
    """Which ground-truth objects to evaluate."""

    root: str | None = param(None, "folder of GSO-layout objects (<name>/model.obj); default $FANCY123_GSO_ROOT",
                             follows="${oc.env:FANCY123_GSO_ROOT,null}")
    names: list[str] | None = param(None, "object names; null = every object under root")
    shard: int = param(0, "evaluate names[shard::num_shards] (split a dataset over jobs)", ge=0)
    num_shards: int = param(1, "number of shards", ge=1)
    inputs: str | None = param(None, "a backbone's real outputs (import mode): the folder of input pictures "
                                     "`fancy123-eval inputs` wrote (<name>.png, inputs.json) and the backbone was run on")
