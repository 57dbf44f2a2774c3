# A bee's action for one step, on its own topic. The world rejects (and counts) an action
# whose bee id is not the topic's, whose step is not the current one, or whose flower does
# not match the harvested slot.
uint32 step
uint32 bee
int32 action          # 0 DO_NOTHING, 1 GROOM_OFFLOAD, 2 GROOM_RECHARGE, 3 + k HARVEST slot k
int32 flower          # the flower in slot k for a harvest, else -1
bool claimed          # this bee sent an OrphanClaim for this step
uint32 rejected       # messages this agent has rejected so far (counted in the summary)
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the key of the bee
