inputs:
- changes:
  - amplitude: 0.05
    kind: walk
    period: 1.0
    seed: 1
    start: 5.0
    step: 0.005
  nominal: 0.25
- changes:
  - amplitude: 0.05
    kind: walk
    period: 1.0
    seed: 2
    start: 5.0
    step: 0.005
  nominal: 0.6
