# The paper's elastic warp as its published code applies it: nS = 3 impulses of alpha * U(-1, 1) per axis, blurred by
# a normalised Gaussian of width sigma, multiplied by alpha again (alpha_scaling: published), p = 0.6. Best on CTU:
# alpha = 100, sigma = 10 at 224 x 224, i.e. a lone impulse moves its neighbourhood by up to alpha^2 / (2 pi sigma^2)
# = 15.9 px. reference_size_px: 224 keeps that look at other input sizes (sigma and the shift scale with the side:
# 9.1 px and sigma 5.7 at the CPU network's 128 px). alpha_scaling: once with n_samples in the thousands is the
# generalised form (see cml.data.transforms.ElasticWarp).
rotation: null
elastic: {n_samples: 3, alpha: 100.0, sigma: 10.0, p: 0.6, alpha_scaling: published, reference_size_px: 224}
photometric: null
bbox_jitter: 0.0
