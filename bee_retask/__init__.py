"""The neural retasking network for orphaned tasks (sec. 4.8): its settings (config), the
attention block it shares with the learners (attention), pair features, the network, its
counterfactual labels and training. It builds on the world library only. See docs/learners.md."""
