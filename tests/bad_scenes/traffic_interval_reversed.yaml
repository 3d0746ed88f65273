# a >= b
traffic:
  interval_m: [500.0, 100.0]
