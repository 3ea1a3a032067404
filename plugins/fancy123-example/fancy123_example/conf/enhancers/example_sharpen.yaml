example_sharpen:
  amount: 0.5       # strength of the unsharp mask
  iterations: 2     # neighbour-averaging rounds of the blur it subtracts
