road:
  lanes: 2
incidents:
  - at_m: 200.0
    lane: 5
