"""The neural retasking network for orphaned tasks (sec. 4.8): pair features, the network, its
counterfactual labels and training. See docs/learners.md."""
