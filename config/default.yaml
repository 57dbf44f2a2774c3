# bee_sim default configuration of the world: every number the paper fixes, and every
# choice we made where it is open (docs/rules.md says which is which). Presets such as
# all_hard.yaml name this file in `extends:` and override a few keys. The learners'
# settings are in learners.yaml, the evaluation study's in experiment.yaml.

env:
  grid: 12                 # g: the grid is g x g (Table 5)
  bees: 10                 # N (Table 5)
  flowers: 100             # M (Table 5)
  horizon: 200             # T, timesteps per episode (the sweep is under evaluation)
  assignment: reachable    # reachable: each flower to a bee whose row can reach it (balanced); random: paper's blind draw
  max_tasks: 24            # task-set slots in an observation (initial task set + adopted orphans)
  max_orphans: 16          # orphan-list slots in an observation (the first 16 orphans by flower id)
  steps_left_scale: 1000   # S: bees observe the steps remaining as min(T - t, S) / S
  action_mask: rules       # the observation's mask: rules (what the rules allow) or pays (also no harvest into a full load, where it would keep nothing; docs/rules.md)

flowers:
  pollen: [10, 20]         # p_j ~ uniform integers, inclusive (about 1,500 per scenario)
  priorities: [0.3, 0.6, 0.99]   # rho: Low / Medium / High
  priority_weights: [1, 1, 1]    # relative draw weights of the priorities
  window_start: [0.0, 0.9] # t_min / T ~ uniform in this range
  window_length: [0.02, 0.1] # (t_max - t_min) / T ~ uniform; narrow, so a window holds few passes (docs/rules.md)
  window_steps: [0, 0]     # [lo, hi]: a window holds lo..hi steps (uniform integers), whatever T; replaces window_length; [0, 0]: off (docs/presets.md)
  hard_fraction: 0.3       # share of flowers with a hard deadline (w_j = 1)
  soft_early_yield: 0.0    # share of pollen (and of the harvest reward) a soft flower gives before its window: it has not bloomed (docs/rules.md)
  soft_late_yield: 0.5     # share a soft flower gives after its window (a soft deadline)

bee:
  energy_max: 2000         # E_max (Table 5)
  energy_min: 0            # E_min: a bee keeps E_min + cost.recharge, the energy to recharge (docs/rules.md)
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
  together: false          # true: the failing bees share one onset and failure step (simultaneous failures, docs/presets.md)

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
