# The paper's protocol: 24 views (3 elevations x 8 azimuths), white background.
res: 512
elevations: [0, 15, 30]
num_azimuths: 8
metrics: [psnr, ssim, lpips, cd, fscore]   # + fid, clip when their weights are installed
samples: 100000        # surface points for Chamfer distance / F-score
