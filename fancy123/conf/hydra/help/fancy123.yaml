# `fancy123 --help`
app_name: fancy123
header: |
  fancy123: make a single-image-to-3D mesh sharp and faithful.
footer: |
  Examples:
    fancy123 backbone=mesh backbone.mesh=out.obj backbone.views=mv.png input=in.png enhancers=[appearance]
    fancy123 -m enhancers.appearance.grid=10,20,40        # a sweep
    fancy123 plugins                                      # every backbone, enhancer, renderer, metric
    fancy123 plugins --settings                           # ... with every setting, its default and range
  Powered by Hydra (https://hydra.cc); `--cfg job` prints the composed config.
template: |
  ${hydra.help.header}
  Config groups (pick one with group=option; enhancers take a list, run in order):
  $APP_CONFIG_GROUPS
  ${hydra.help.footer}
