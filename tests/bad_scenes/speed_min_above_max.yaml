# truncated Gaussian bounds reversed
traffic:
  speed:
    min_mps: 30.0
    max_mps: 20.0
