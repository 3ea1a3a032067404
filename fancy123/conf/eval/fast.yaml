# A quick look (tests, development): low resolution, fewer samples. Not for published numbers.
res: 128
elevations: [0, 15, 30]
num_azimuths: 8
metrics: [psnr, ssim, lpips, cd, fscore]
samples: 20000
