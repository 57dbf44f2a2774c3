# The retask node's decision for one step: flowers[i] goes to bees[i].
uint32 step
int32[] flowers
int32[] bees
