road:
  lanes: 2
  lanes: 3
