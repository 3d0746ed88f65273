# traffic density must be > 0 vehicles per km per lane
traffic:
  density_per_km_per_lane: -5
