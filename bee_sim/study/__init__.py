"""The evaluation study of the paper's section 5: `bee-sim evaluate`.

    spec     the experiment file (config/experiment.yaml): schema and loader
    cells    one model at one horizon over every scenario and run; cache keys
    runner   cells in parallel worker processes, cached, with progress
    stats    mean ± std and Wilcoxon rank-sum p-values
    tables   the paper's Tables 6, 7 and 8 as Markdown and CSV
    figure   Figure 3 (pollen vs T) and the same plot for other metrics
    paper    the paper's published numbers, to print ours beside them
    report   the run folder's results, and publishing them to results/<name>/
    cli      `register(subparsers, load_run=None)`: the evaluate and milp subcommands

The study sits above the world library and the learners and beside the ROS 2 layer, which it
never imports: a recording reader comes in from bee_sim.cli as `load_run`. The milp command
itself lives with the MILP (bee_sim.milp.command).
"""
