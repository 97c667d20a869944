# Paper: rotation uniform in +-180 degrees (p 0.9) about the bbox centre, then the published elastic warp (see
# elastic.yaml).
rotation: {limit_deg: 180.0, p: 0.9}
elastic: {n_samples: 3, alpha: 100.0, sigma: 10.0, p: 0.6, alpha_scaling: published, reference_size_px: 224}
photometric: null
bbox_jitter: 0.0
