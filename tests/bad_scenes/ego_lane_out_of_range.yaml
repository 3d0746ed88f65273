# lanes are 0 and 1 only
road:
  lanes: 2
ego:
  lane: 2
