# A bee asks to adopt orphans: a score above retask.adopt_threshold is a claim.
uint32 step
uint32 bee
int32[] flowers
float64[] scores      # float64, so ties are settled exactly as in process
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the key of the bee
