# What the world applied at one step, after checking every message: replaying these through
# the core reproduces the episode exactly (replay --render, the MILP's scenario check).
uint32 step
int32[] actions          # per bee: the action applied (0 for bees that did not act)
bool[] acted             # per bee: active at this step
int32[] adopted_flowers  # orphans adopted at the end of this step ...
int32[] adopted_bees     # ... and by whom
float64[] rewards        # per bee, eq. 11
