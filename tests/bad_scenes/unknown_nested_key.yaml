# typo in a field name
road:
  lanse: 3
