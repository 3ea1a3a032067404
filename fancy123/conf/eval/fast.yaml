# A quick look (tests, development): low resolution, fewer samples. Not for published numbers.
defaults:
  - default
  - _self_

res: 128
samples: 20000
