camera:
  width_px: 0
