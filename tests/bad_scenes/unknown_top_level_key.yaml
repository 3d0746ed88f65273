# typo in a section name
wether:
  fog_mor_m: 80.0
