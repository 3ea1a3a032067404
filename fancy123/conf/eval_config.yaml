# fancy123-eval: the paper's protocol over ground-truth objects. Shares the run config of
# `fancy123` (backbone, enhancers, renderer) and adds `data` and the `eval` group.
defaults:
  - backbone: simulated
  - enhancers: [unproject]
  - renderer: torch
  - eval: default
  - _self_

data:
  root: ${oc.env:FANCY123_GSO_ROOT,null}   # folder of GSO-layout objects (<name>/model.obj)
  names: null          # list of object names; null = all under root
  shard: 0             # evaluate names[shard::num_shards] (split a dataset over jobs)
  num_shards: 1

input: null
input_res: 512
input_background_removal: null
device: auto
seed: 0
progress: true
output:
  stages: false        # per-object stage meshes (large); the metrics need none
  report: false
  report_res: 256

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
