# a section must be a mapping, not a number
road: 5
