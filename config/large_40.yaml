# Four times the paper's world (its limitation 4: "larger grids as future work"): 40 bees and
# 400 flowers on a 40 x 40 grid (one row per bee, as the paper's 10 bees on 12 rows). The
# per-bee density stays the paper's: 10 flowers per bee, so the task slots stay 24; the shared
# orphan list grows with the bees (16 per 10). Over ROS 2, run it with several bees per
# agent process: `ros2 run bee_sim world --config large_40 --bees-per-process 10`
# (docs/presets.md, docs/ros.md).
extends: default.yaml

env:
  horizon: 667            # 200 x 40 / 12: as many laps of the grid as the paper's T = 200 on 12 columns
  grid: 40
  bees: 40
  flowers: 400
  max_orphans: 64
