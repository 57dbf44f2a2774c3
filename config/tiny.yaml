# A small world for tests and smoke runs: same rules, fewer of everything.
extends: default.yaml

env:
  grid: 6
  bees: 4
  flowers: 12
  horizon: 40
  max_tasks: 12
  max_orphans: 12

failures:
  fraction: 0.5
  onset: [0.1, 0.4]
  p_fail: 0.3
