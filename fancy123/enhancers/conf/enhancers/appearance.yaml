# Appearance enhancement (paper sec. 3.3): one G x G x 2 offset grid per MV image, optimised
# so the unprojected-then-re-rendered mesh equals the warped images.
appearance:
  grid: 20             # G: offset-grid nodes per side (20 for 320 px views: one per 16 px)
  iterations: 100
  lr: 0.1
  w_rgb: 1.0
  w_alpha: 1.0
  w_smooth: 0.001
  erode_px: 3
  alpha_threshold: 0.96
  cos_floor: 0.05
