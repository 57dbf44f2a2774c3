# One bee's local observation at one step (eq. 1): itself, the time and its task set. The
# shared orphan list comes on its own topic (OrphanList); `orphans_step` names the version this
# step goes with. Arrays are flat and row-major; the feature order is
# bee_sim.core.world.BEE_FEATURES and FLOWER_FEATURES. Published on that bee's topic only.
uint32 step
uint32 bee
int32 row             # the bee's cell (bee_state has it as shares of the grid)
int32 col
float32[] bee_state   # 7: x, y, load, terminated, energy, time, steps_left
int32[] task_ids      # K flower ids, -1 where the slot is empty
float32[] tasks       # K x 9
uint8[] task_mask     # K
uint8[] action_mask   # 3 + K: what the rules allow now
bool resend           # a repeat for a step whose action the world has not received
uint32 orphans_step   # the step stamp of the orphan list this step goes with
string ended          # "" while the bee is active; else why it is gone (stochastic, lost): exit
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the bee's key
