# name must be a string
name: 123
