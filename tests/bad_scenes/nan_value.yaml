weather:
  fog_mor_m: .nan
