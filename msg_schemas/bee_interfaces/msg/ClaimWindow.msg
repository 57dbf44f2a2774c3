# The world asks the retask node to settle this step's claims.
uint32 step
int32[] orphans       # the orphan list of this step, by slot (-1 where empty)
uint32[] active       # bees that may adopt (after this step's energy failures)
uint32[] claimers     # bees that said they claimed; the retask node waits for their claims
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the key of the retask node
