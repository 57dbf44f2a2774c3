"""Learned hierarchical agents (sec. 4.2-4.7): their config, encoders, coordinator/worker,
DDQN, REINFORCE, the learned policies and `bee-sim train`. See docs/learners.md.

Bottom to top: config; encoders, hierarchy, sampling; acting (LearnedPolicy), checkpoint;
loop (what both trainers share); ddqn, pg; algos (the registry); policy (the entry points
make_ddqn, make_pg), train; cli. Importing the package loads nothing (no torch)."""
