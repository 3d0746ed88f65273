traffic:
  interval_m: [-150.0, 0.0, 900.0]
