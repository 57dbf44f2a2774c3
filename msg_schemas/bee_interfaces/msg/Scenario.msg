# Everything an episode is fixed by: published once by the world (transient_local), so late
# joiners and recorders get it. With config_yaml it rebuilds the run exactly.
uint64 seed
int32 grid
int32 horizon
Flower[] flowers
int32[] bee_row
int32[] bee_col       # column at step 0
int32[] fail_step     # the pre-sampled failure step of each bee, -1 for none
string config_yaml    # the validated config of the run (rules, costs, rewards, policy settings)
string policy         # the policy the agents were asked to run
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the key of the run
