# Paper: rotation uniform in +-180 degrees with probability 0.9, about the bbox centre, canvas enlarged.
rotation: {limit_deg: 180.0, p: 0.9}
elastic: null
photometric: null
bbox_jitter: 0.0
