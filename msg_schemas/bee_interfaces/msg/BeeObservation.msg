# One bee's local observation at one step (eq. 1): itself, the time, its task set and the
# shared orphan list as this bee sees it. Arrays are flat and row-major; the feature order is
# bee_sim.core.world.BEE_FEATURES and FLOWER_FEATURES. Published on that bee's topic only.
uint32 step
uint32 bee
float32[] bee_state   # 6: x, y, load, terminated, energy, time
int32[] task_ids      # K flower ids, -1 where the slot is empty
float32[] tasks       # K x 9
uint8[] task_mask     # K
int32[] orphan_ids    # O flower ids, -1 where empty
float32[] orphans     # O x 9 (in_reach is this bee's)
uint8[] orphan_mask   # O
uint8[] action_mask   # 3 + K: what the rules allow now
bool resend           # a repeat for a step whose action the world has not received
