traffic:
  interval_m: [-150.0, .inf]
