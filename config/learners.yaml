# The learners' settings (bee_agents, bee_retask): Tables 4 and 5 and our choices
# (docs/learners.md). `bee-sim train` reads this file beside a world config (default.yaml
# or a preset); `--set ddqn.lr_goal=...` overrides a key here as `--set env.grid=...` does
# one of the world.

ddqn:                      # Table 4; the rest are our choices (docs/learners.md)
  gamma: 0.99
  lr_worker: 3.0e-5        # encoder + worker
  lr_goal: 1.0e-3          # coordinator (goal Q head)
  buffer: 50000
  batch: 64
  epsilon_start: 1.0
  epsilon_end: 0.05
  epsilon_fraction: 1.0    # share of training over which epsilon decays linearly ("full training horizon")
  target_update: 100       # gradient steps between hard copies to the target network
  grad_clip: 1.0
  embed_dim: 256
  heads: 8
  learning_starts: 2000    # agent transitions in the buffer before the first update
  update_every: 4          # batched env steps (~100 bee transitions each) between gradient updates
  reward_scale: 0.1        # env reward x this before learning (the env's reward is unchanged)
  resource_goal_mask: true # no GROOM_OFFLOAD on an empty load, no GROOM_RECHARGE at full energy
  groom_sets: shared       # eq. 14 as written: both groom goals allow offload and recharge; split: GROOM_OFFLOAD -> offload, GROOM_RECHARGE -> recharge
  steps_left: false        # true: the encoder also embeds the steps remaining (env.steps_left_scale), not only t / T
  bee_freqs: 0             # >0: MLP_bee also sees sin / cos of the load and energy shares at 2^k pi, k < bee_freqs (0: Table 3's x_bee alone)
  distance_shaping: true   # Delta Q_j of sec. 4.6
  pos_freqs: 8             # omega_k = 2^k, k < pos_freqs (eq. 13; d/8 = 8 at d = 64)
  query_dim: 32            # the learnable attention-pool query q (sec. 4.3)
  time_scale: 1000         # t/T is embedded as t/T * this many steps (T_max of sec. 4.5)
  harvest_range: 1         # d_harvest, cells (rule 4)

pg:                        # Table 4; the rest are our choices (docs/learners.md)
  gamma: 0.99
  lr: 0.001                # Table 4 says 0.005: it stalls or diverges here (docs/learners.md)
  update_interval: 10      # one gradient step per this many rollout timesteps (all bees, all envs)
  value_coef: 0.5
  entropy_coef: 0.01
  grad_clip: 1.0
  embed_dim: 64
  heads: 4
  reward_scale: 0.01       # env reward x this before computing returns
  normalize_advantage: false # true standardises A_t per update (it stalled PG at 0.005)
  resource_goal_mask: true # the resource-aware goal mask m_t of sec. 4.7
  groom_sets: shared       # eq. 14 as written: both groom goals allow offload and recharge; split: GROOM_OFFLOAD -> offload, GROOM_RECHARGE -> recharge
  steps_left: false        # true: the encoder also embeds the steps remaining (env.steps_left_scale), not only t / T
  bee_freqs: 0             # >0: MLP_bee also sees sin / cos of the load and energy shares at 2^k pi, k < bee_freqs (0: Table 3's x_bee alone)
  distance_shaping: false  # the Delta Q_j term is DDQN's (sec. 4.6)
  retask_coef: 1.0         # weight of the joint retask term of eq. 18 (0 keeps the net frozen)
  act: sample              # a trained PG acts by sampling its two distributions (the policy REINFORCE optimised) or by their modes
  pos_freqs: 8
  query_dim: 32
  time_scale: 1000
  harvest_range: 1

hdrl:                      # the default learned policy: PG's network taught by imitation (docs/learners.md)
  teacher: rollout         # whose actions the learner imitates: greedy, or greedy improved by rollouts of each allowed action
  lookahead: 30            # the rollout teacher plays greedy this many steps after each tried action
  rounds: 2                # round 0 plays the teacher's actions; rounds 1.. play the learner's (DAgger)
  rollouts: 3              # batched rollouts (training.envs scenarios each) played per round
  horizons: [100, 200, 400] # T of a round's rollouts, in turn (hdrl's own; training.horizons is DDQN's and PG's)
  beta: 0.0                # after round 0: the share of bee-steps where the teacher's action is played
  epochs: 4                # passes over all the data gathered so far, after each round
  batch: 512
  lr: 1.0e-3
  gamma: 0.99              # the fine-tuning's discount (imitation has none)
  reward_scale: 0.01       # stored pollen x this is a bee's fine-tuning reward
  grad_clip: 1.0
  embed_dim: 64
  heads: 4
  resource_goal_mask: true
  groom_sets: shared       # eq. 14 as written: both groom goals allow offload and recharge; split: GROOM_OFFLOAD -> offload, GROOM_RECHARGE -> recharge
  steps_left: false        # true: the encoder also embeds the steps remaining (env.steps_left_scale), not only t / T
  bee_freqs: 0             # >0: MLP_bee also sees sin / cos of the load and energy shares at 2^k pi, k < bee_freqs (0: Table 3's x_bee alone)
  distance_shaping: false
  pos_freqs: 8
  query_dim: 32
  time_scale: 1000
  harvest_range: 1
  finetune:                # after imitation: PPO on the pollen each bee stores (docs/learners.md)
    updates: 0             # PPO iterations, one batched rollout each (0: imitation only, as hdrl.pt)
    horizons: [100, 200, 400] # T of an iteration's rollout, in turn
    lr: 3.0e-5             # the policy's: small, so it moves from the imitation it starts from
    value_lr: 1.0e-3       # the critic's (a value head imitation never trained)
    value_warmup: 2        # the first iterations fit only the critic
    epochs: 4              # passes over an iteration's bee-steps
    batch: 512
    clip: 0.2              # PPO's epsilon
    gae_lambda: 0.95
    entropy_coef: 0.0

training:                  # Table 5, and how we run it (docs/learners.md)
  episodes: 300            # single-scenario episodes (envs of them per batched rollout)
  seed: 0                  # scenario seeds seed*1000003 + episode index; also the torch seed
  envs: 10                 # scenarios stepped together in the batched env
  horizons: [100, 200, 400] # T of each batched rollout, in turn (one network for every T: docs/learners.md)
  eval_every: 50           # episodes between evaluations against greedy (and checkpoints)
  eval_scenarios: 5        # scenarios per evaluation
  eval_seed: 500000        # validation scenario seeds start here (held out from training and tests)
  threads: 1               # torch intra-op threads
  save_dtype: float16      # dtype of the policy weights in a checkpoint (float16 keeps files small)
  keep: best               # <algo>.pt is the evaluation with the best validation pollen (best) or the latest (last); last.pt is always the latest
  device: cpu              # where hdrl's updates run: cpu or cuda (its rollouts stay on the CPU)

retask_net:                # the neural retasking network of sec. 4.8
  embed_dim: 32
  heads: 4                 # "4-head MHA"
  lr: 1.0e-3
  l2: 1.0e-4               # lambda of eq. 17
  epochs: 40
  batch: 256
  label_scenarios: 40      # scenarios rolled out for counterfactual labels
  label_margin: 0.0        # y = 1 when adopting gains more than this much pollen
  path_scale: 5.0          # s_path = exp(-Delta_d / 5)
  unreachable_detour: 2    # Delta_d for a flower the bee's row never reaches, in laps of g steps
  urgent_above: 0.9        # n_urgent counts open tasks with urgency u_j >= this
  seed: 0
