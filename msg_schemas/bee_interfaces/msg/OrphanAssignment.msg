# The retask node's decision for one step: flowers[i] goes to bees[i]. One for a step the world
# has already applied, with no flowers, is the node's report of what it has rejected.
uint32 step
int32[] flowers
int32[] bees
uint32 rejected       # messages the retask node has rejected so far
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the key of the retask node
