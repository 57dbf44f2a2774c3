# A process of the episode saying it has the scenario and is subscribed; repeated until the
# world starts the episode.
string role           # agent | retask
uint32 bee            # the agent's bee (0 for the retask node)
int32 pid
string host
string policy
uint32[] hears        # the retask node: the bees whose claims it hears (the world waits for all)
string run            # the run this message belongs to (bee_sim.ros.auth)
uint8[] mac           # HMAC-SHA256 over every other field, with the key of the bee (the retask node's own key for role retask)
