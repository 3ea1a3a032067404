# A preset: `enhancers=[unproject,example_sharpen_strong]` runs example_sharpen with these
# settings (its defaults come from fancy123_example.SharpenConfig, composed first).
defaults:
  - example_sharpen
  - _self_

example_sharpen:
  amount: 1.5
  iterations: 3
