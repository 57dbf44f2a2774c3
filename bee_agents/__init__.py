"""Learned hierarchical agents (sec. 4.2-4.7): encoders, coordinator/worker, DDQN, REINFORCE,
the learned Policy objects and `bee-sim train`. See docs/learners.md."""
