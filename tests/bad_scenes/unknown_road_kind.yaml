road:
  kind: twisty
