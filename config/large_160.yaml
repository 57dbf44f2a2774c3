# Sixteen times the paper's world (its limitation 4): 160 bees and 1,600 flowers on a
# 160 x 160 grid, one row per bee; 10 flowers per bee as in the paper, so the task slots stay
# 24, and the orphan list grows with the bees (16 per 10). Over ROS 2:
# `ros2 run bee_sim world --config large_160 --bees-per-process 40` (docs/presets.md).
extends: default.yaml

env:
  horizon: 2667            # 200 x 160 / 12: as many laps of the grid as the paper's T = 200 on 12 columns
  grid: 160
  bees: 160
  flowers: 1600
  max_orphans: 256
