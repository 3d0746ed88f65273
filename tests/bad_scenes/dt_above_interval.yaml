cp:
  interval_s: 2.0
  dt_s: 5.0
