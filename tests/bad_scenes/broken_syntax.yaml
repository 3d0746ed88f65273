road:
  lanes: [3, 4
  kind: straight
