rotation: null
elastic: null
photometric: null
bbox_jitter: 0.0
