# Tight capacity with an offload cost: a load of 30 holds one or two flowers (10-20 pollen
# each), so a bee must offload (a step, 20 energy) between harvests or lose pollen; windows
# in steps keep long horizons hard (docs/presets.md).
extends: default.yaml

flowers:
  window_steps: [4, 20]

bee:
  capacity: 30
  cost:
    offload: 20
