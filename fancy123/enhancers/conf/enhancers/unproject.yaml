# Direct unprojection of the backbone's MV images onto the mesh (the paper's ghosting baseline).
unproject:
  erode_px: 3          # erode each view's foreground mask before sampling
  alpha_threshold: 0.96  # foreground if alpha > 245/255
  cos_floor: 0.05      # weights cos^2 below this cosine are zero
