# weather.fog_mor_m must be a number of metres or null
weather:
  fog_mor_m: thick
