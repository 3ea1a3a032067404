# Fancy123 primary config: which components run, in which order. Every setting's default is
# declared once, in a config dataclass beside its code (fancy123.conf.run.RunConfig for the
# top level, one per backbone / enhancer / renderer); the registry stores them in Hydra's
# ConfigStore under these groups. `fancy123 --cfg job` prints the composed config.
defaults:
  - backbone: simulated
  - enhancers: [appearance, fidelity]   # the paper's order (appearance before fidelity); `enhancers=[]` runs none
  - renderer: torch
  - run_defaults       # input, input_res, input_background_removal, device, seed, progress, output
  - override hydra/help: fancy123
  - _self_

hydra:
  callbacks:
    sweep_comparison:   # a multirun's comparison.png: every job's final stage side by side (fancy123.sweep)
      _target_: fancy123.sweep.SweepComparison
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  job_logging:
    handlers:
      file:
        mode: w    # cli.log holds this run's log only (Hydra's default appends forever)
        delay: true  # opened at the first log line, after the checks: a refused run leaves the last cli.log
