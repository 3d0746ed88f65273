weather:
  fog_mor_m: -10.0
