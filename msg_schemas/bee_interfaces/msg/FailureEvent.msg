# A bee has failed; its unharvested tasks are orphans from now on.
uint32 step           # the step from which the bee is gone
uint32 bee
string cause          # stochastic | energy | lost
int32[] orphaned      # flower ids of its unharvested tasks
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the key of the run
