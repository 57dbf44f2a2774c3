# A bee has failed; its unharvested tasks are orphans from now on.
uint32 step           # the step from which the bee is gone
uint32 bee
string cause          # stochastic | energy | lost
int32[] orphaned      # flower ids of its unharvested tasks
