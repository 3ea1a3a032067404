# Direct unprojection of the backbone's MV images onto the mesh (the paper's ghosting baseline).
unproject:
  alpha_threshold: 0.9608  # foreground if alpha > 245/255
  erode_px: 3          # erode each view's foreground mask before sampling
  min_cos: 0.05        # views more grazing than this cosine give no colour
  cos_power: 2.0       # weight = cos ** cos_power
  depth_tol: 0.01      # relative tolerance of the front-surface depth test
  # Deviation from the paper's P (which propagates neighbours' colours to vertices no view sees):
  # an LRM mesh already has colours there, a better guess than propagation (meshes without
  # colours still propagate). +0.3-0.5 dB 24-view PSNR on 4 GSO objects for both enhancers.
  keep_unseen: true
