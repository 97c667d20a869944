# Paper's elastic warping (best on CTU: alpha=100, sigma=10; nS and p are not given in the paper).
# With a normalised Gaussian the peak shift of one impulse is alpha/(2 pi sigma^2) = 0.16 px; nS=1000 impulses on
# 224x224 give about 0.2 px standard deviation (see cml.data.transforms.ElasticWarp). Raise alpha for stronger warps.
rotation: null
elastic: {n_samples: 1000, alpha: 100.0, sigma: 10.0, p: 0.5}
