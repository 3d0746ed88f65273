traffic:
  types:
    bus: {share: 1.0, length_m: 12.0, width_m: 2.5, height_m: 3.2}
