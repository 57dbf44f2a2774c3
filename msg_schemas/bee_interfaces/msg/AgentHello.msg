# A process of the episode saying it has the scenario and is subscribed; repeated until the
# world starts the episode.
string role           # agent | retask
uint32 bee            # the agent's bee (0 for the retask node)
int32 pid
string host
string policy
