# An agent saying it has the scenario and is subscribed; repeated until the episode starts.
uint32 bee
int32 pid
string host
string policy
