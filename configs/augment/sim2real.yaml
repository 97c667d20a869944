# Training on rendered garments for real cameras: the paper's rotation and published elastic warp, plus what the
# renderer lacks (cml.data.transforms.photometric): grey/white/black fabrics, colour and exposure, sensor noise, blur,
# JPEG, and detector-like bbox jitter (each side moved by up to 8 % of the box).
rotation: {limit_deg: 180.0, p: 0.9}
elastic: {n_samples: 3, alpha: 100.0, sigma: 10.0, p: 0.6, alpha_scaling: published, reference_size_px: 224}
photometric: {gray: 0.3, color: 0.8, noise: 0.3, blur: 0.3, jpeg: 0.5}
bbox_jitter: 0.08
