rotation: {limit_deg: 180.0, p: 0.9}
elastic: {n_samples: 1000, alpha: 100.0, sigma: 10.0, p: 0.5}
