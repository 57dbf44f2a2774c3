# The evaluation study of the paper's section 5: `bee-sim evaluate --config config/experiment.yaml`.
# Every key is required unless marked optional; `--set key=value` overrides one for a run,
# e.g. --set horizons=[100,500,1000] --set scenarios=3. docs/results.md discusses the output.
# The study writes into its run folder (`out`, under runs/, which git ignores); only
# `bee-sim evaluate ... --publish` copies the results (not the cell cache) to results/<name>/.

name: paper                # the study's name (titles, report)
out: runs/study/paper      # run folder: tables, p-values, figures, report, cells/ (the cache)

env:
  config: default          # world config file or preset (config/*.yaml)
  overrides:               # optional dotted-key overrides of that config
    flowers.hard_fraction: 1.0   # all-hard windows, as the paper's MILP and Figure 3

# any subset of: random, greedy, ddqn, pg, hdrl (or any policy make_policy knows),
# milp_paper (perfect information, no failures), milp_oracle (knows the failure steps, may
# adopt orphans), milp_static (the paper plan played with failures, no retasking),
# milp_paper_literal (sec. 4.9 as written: harvests only, no offload; its objective, docs/milp.md).
# A learned model whose checkpoint is missing is reported and left out.
models: [random, greedy, ddqn, pg, hdrl, milp_paper, milp_oracle, milp_static, milp_paper_literal]
checkpoints: {}            # optional: {ddqn: path/to/ddqn.pt}; default checkpoints/<model>.pt

horizons: [100, 200, 300, 400, 500, 600, 700, 800, 900, 1000]   # T sweep (Table 5)
scenarios: 10              # held-out scenarios per cell (Table 5)
runs: 3                    # independent runs per cell (Table 5): the policy is reseeded per run
seed: 1000000              # scenario seeds seed..seed+scenarios-1, away from training/validation

milp:
  solver: cbc              # cbc (PuLP's bundled CBC) or highs
  time_limit: 60           # seconds per solve
  gap: 0.0                 # relative gap to stop at (0: prove optimality)

figures: [pollen]          # optional: pollen (Figure 3), efficiency, hd_percent, flowers
recordings: [out/run]     # optional: recorded runs (bags) to compare with the MILP (skipped if absent); `scripts/dev.sh demo` writes out/run
workers: 0                 # worker processes; 0: one per core
