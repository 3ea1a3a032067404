# fancy123-eval: the paper's protocol over ground-truth objects. The run config of `fancy123`
# (config.yaml) plus the `eval` group and `data`; evaluation's own defaults are the overrides below.
defaults:
  - config
  - eval: default
  - data_defaults      # data.root, data.names, data.shard, data.num_shards (fancy123.eval.config.DataConfig)
  - override enhancers: [unproject]
  - _self_

output:
  stages: false        # per-object stage meshes (large); the metrics need none
  report: false
  turntable: false

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/eval/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
