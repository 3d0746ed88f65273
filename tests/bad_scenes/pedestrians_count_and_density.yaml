pedestrians:
  count: 12
  density_per_km: 40.0
