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
  alpha_threshold: 0.9608  # foreground if alpha > 245/255
  min_cos: 0.05        # views more grazing than this cosine give no colour
  # --- additions (fancy123.enhancers.appearance docstring; measured in docs/results.md) ---
  grid_ref_res: 320    # G shrinks with views smaller than this (G = grid * res / 320, >= 4), never grows
  opt_res: 160         # optimise at most at this size; fields are in full-res pixels (0 = full size)
  # Deviation from the paper's loss: anchor the views' consensus to the geometry with the MV
  # normal maps when the backbone gives them (warped like the images): MSE(warped normals,
  # mesh normals). Without it the views agree with each other but stay offset from the truth
  # (24-view PSNR gap closure 0.61 -> 0.77 on 8 GSO objects). No effect when views have no normals.
  w_normal: 1.0
  w_consensus: 0.0     # least-squares surface drift penalty (px^2); hurt with 2-3 views per vertex
  w_vertex: 0.0        # vertex-space colour variance term (no re-render)
  alpha_blur_px: 0.0   # Gaussian sigma on both alphas of the alpha term (full-res px)
  robust_eps: 0.0      # > 0: Charbonnier RGB residual
  levels: 1            # > 1: coarse-to-fine sum of grids G / 2^l
  band_px: 16          # alpha term evaluated this close to a silhouette (full-res px)
  cos_power: 2.0
  depth_tol: 0.01
  cpu_threads: 1       # torch threads for the loop on CPU (small ops: 1 is faster than 2; 0 = as is)
  save_views: true     # write the warped views as <stage>_views.png
  # Deviation from the paper's P (which propagates neighbours' colours to vertices no view sees):
  # an LRM mesh already has colours there, a better guess than propagation (meshes without
  # colours still propagate). +0.3-0.5 dB 24-view PSNR on 4 GSO objects for both enhancers.
  keep_unseen: true
