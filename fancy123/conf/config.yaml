# Fancy123 primary config. Component configs live beside their code and reach Hydra's
# search path through the fancy123 SearchPathPlugin (built-ins and installed plugins alike).
defaults:
  - backbone: simulated
  - enhancers: [unproject, appearance]   # run in this order; `enhancers=[]` runs none
  - renderer: torch
  - override hydra/help: fancy123
  - _self_

input: null            # the input picture (RGBA PNG); backbones that need one read it
input_res: 512         # side of the recentred input image
input_background_removal: null   # null (needs RGBA) or rembg
device: auto           # auto | cpu | cuda | cuda:N
seed: 0
progress: true         # progress bars in long loops
output:
  stages: true         # write stages/NN_<stage>.glb after each stage
  report: true         # write report.png
  report_res: 256      # render size of each report tile

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
