"""Learned hierarchical agents (DDQN, REINFORCE) and their encoders: see issue 4. Empty for now."""
