# road.lanes must be an integer
road:
  lanes: three
