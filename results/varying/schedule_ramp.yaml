inputs:
- nominal: 0.25
- changes:
  - end: 30
    kind: ramp
    start: 10
    to: 0.8
  nominal: 0.6
