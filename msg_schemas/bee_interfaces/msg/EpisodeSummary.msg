# The score of a finished (or interrupted) episode, and what the service saw.
uint64 seed
uint32 steps
bool complete              # true only when the episode ran to its end with no bee lost to a fault
string policy
float64 pollen
float64 pollen_available
float64 efficiency         # % of pollen available
uint32 flowers
uint32 flowers_total
float64 hd_percent
uint32 failures
uint32 failures_lost
uint32 orphans
uint32 orphans_adopted
uint32 invalid_actions     # allowed by the protocol, not by the rules: done as DO_NOTHING
uint32 late_actions        # missed the step deadline: done as DO_NOTHING
uint32 rejected_messages   # malformed, stale or spoofed: never applied
string score_json          # bee_sim.core.Score as JSON, every field
string outcome             # "complete", or what went wrong (interrupted, bees lost, ...)
uint32 foreign_messages    # messages of another run heard in this run's topics: ignored
string run
