defaults:
  - default
uniformizing_weight: 0.0
