# Paper's elastic warping (best on CTU: alpha=100, sigma=10).
rotation: null
elastic: {n_samples: 20, alpha: 100.0, sigma: 10.0, p: 0.9}
