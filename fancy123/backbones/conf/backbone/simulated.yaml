# Ground-truth scan with seeded, controlled backbone defects (SPEC section 5). Evaluation
# only: the ground truth is kept where only evaluation reads it.
name: simulated
object: null           # GSO-layout folder (model.obj + texture); null = the bundled example
convention: instantmesh
input_elevation: 0.0
input_azimuth: -30.0
input_res: ${input_res}
view_res: null         # null = the convention's tile size
mv_warp_px: 3.0        # RMS of each MV image's smooth random displacement, pixels of a tile
mv_warp_nodes: 4       # lattice size of the random warp (lower = smoother)
remesh_faces: 50000    # target face count of the re-meshed initial mesh
distort: 0.08          # relative low-frequency shape distortion; 0 = none
blur: 0.02             # colour low-pass std along the surface, world units (radius 1); 0 = sharp
seed: ${seed}
