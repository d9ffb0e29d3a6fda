inputs:
- changes:
  - at: 15.0
    kind: step
    to: 0.35
  nominal: 0.25
- changes:
  - at: 15.0
    kind: step
    to: 0.45
  nominal: 0.6
