weather:
  fog_mor_m: 0
