# What the world applied at one step, after checking every message: replaying these through
# the core reproduces the episode exactly (replay --render, the MILP's scenario check).
uint32 step
int32[] actions          # per bee: the action applied (0 for bees that did not act)
bool[] acted             # per bee: active at this step
int32[] adopted_flowers  # orphans given away at the end of this step (the retask node's
int32[] adopted_bees     # winners; one whose task set is full drops it and is counted)
float64[] rewards        # per bee, eq. 11
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the key of the run
