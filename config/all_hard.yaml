# Every flower carries a hard deadline, as in the paper's Figure 3 and its MILP.
extends: default.yaml

flowers:
  hard_fraction: 1.0
