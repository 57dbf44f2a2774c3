# The shared orphan list (the only thing the bees share), published by the world
# whenever it changes: each bee's observation names the version (step) it goes with.
uint32 step
Flower[] orphans      # owner is the failed bee the flower came from
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the key of the run (every participant holds it)
