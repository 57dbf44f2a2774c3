# bee_sim default configuration: every number the paper fixes, and every choice
# we made where it is open (docs/rules.md says which is which). Presets such as
# all_hard.yaml name this file in `extends:` and override a few keys.

env:
  grid: 12                 # g: the grid is g x g (Table 5)
  bees: 10                 # N (Table 5)
  flowers: 100             # M (Table 5)
  horizon: 200             # T, timesteps per episode (the sweep is under evaluation)
  assignment: reachable    # reachable: each flower to a bee whose row can reach it (balanced); random: paper's blind draw
  max_tasks: 24            # task-set slots in an observation (initial task set + adopted orphans)
  max_orphans: 16          # orphan-list slots in an observation (the first 16 orphans by flower id)

flowers:
  pollen: [10, 20]         # p_j ~ uniform integers, inclusive (about 1,500 per scenario)
  priorities: [0.3, 0.6, 0.99]   # rho: Low / Medium / High
  priority_weights: [1, 1, 1]    # relative draw weights of the priorities
  window_start: [0.0, 0.9] # t_min / T ~ uniform in this range
  window_length: [0.02, 0.1] # (t_max - t_min) / T ~ uniform; narrow, so a window holds few passes (docs/rules.md)
  hard_fraction: 0.3       # share of flowers with a hard deadline (w_j = 1)
  soft_early_yield: 0.0    # share of pollen (and of the harvest reward) a soft flower gives before its window: it has not bloomed (docs/rules.md)
  soft_late_yield: 0.5     # share a soft flower gives after its window (a soft deadline)

bee:
  energy_max: 2000         # E_max (Table 5)
  energy_min: 0            # E_min: a bee whose energy falls to this fails
  capacity: 100            # C_max, pollen a bee can carry (Table 5)
  cost:                    # energy per action (Table 2)
    do_nothing: 1
    offload: 5
    recharge: 5
    harvest: 10

failures:
  fraction: 0.3            # share of bees given a failure at scenario creation (Table 5)
  onset: [0.1, 0.6]        # the failure may start in this part of the horizon (fractions of T)
  p_fail: 0.3              # then fails each step with this probability (eq. 6)

reward:                    # Table 1 and eqs. 7-11
  harvest: 10
  groom: 10                # useful grooming only (see below)
  do_nothing: 0
  missed_harvest: -10
  missed_offload: -10
  missed_recharge: -10
  hard_deadline: 20
  cooperation:             # phi of eq. 9
    low: 5
    alt: 5
    same: 10
    none: 15
  useful_offload_above: 0.5    # an offload is useful when the load is at least this share of capacity
  useful_recharge_below: 0.5   # a recharge is useful when energy is below this share of E_max
  low_energy_below: 0.1        # below this share of E_max a step without recharge is a missed recharge
  pay_lost_pollen: false       # false: a harvest's rewards are scaled by the share of its pollen that fits in the load (docs/rules.md)

retask:
  adopt_threshold: 0.5     # a claim with score above this asks to adopt the orphan (p_adopt > 0.5, sec. 4.8)

greedy:                    # the reference heuristic
  recharge_below: 0.1      # recharge when energy share falls below this
  offload_above: 0.8       # offload when load share reaches this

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
  distance_shaping: false  # the Delta Q_j term is DDQN's (sec. 4.6)
  retask_coef: 1.0         # weight of the joint retask term of eq. 18 (0 keeps the net frozen)
  act: sample              # a trained PG acts by sampling its two distributions (the policy REINFORCE optimised) or by their modes
  pos_freqs: 8
  query_dim: 32
  time_scale: 1000
  harvest_range: 1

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

evaluation:                # Table 5
  horizons: [100, 200, 300, 400, 500, 600, 700, 800, 900, 1000]
  scenarios: 10
  runs: 3
  seed: 1000000            # held-out scenario seeds start here, far from training seeds
