# What one agent needs to play its bee, and nothing more (need to know): the rules, its own
# start and its own task set. Latched on that bee's topic. No bee's pre-sampled failure step is
# in it: failures are not foreseen.
uint64 seed
uint32 bee
int32 grid
int32 horizon
int32 row             # the bee's start
int32 col
Flower[] tasks        # its own task set at step 0
string config_yaml    # the validated config of the run (rules, costs, rewards, policy settings)
string policy         # the policy the world asks for
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the bee's key
