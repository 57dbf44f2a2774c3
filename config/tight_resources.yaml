# Tight energy and tight capacity together: E_max = 60 and a load of 30 with a 20-energy
# offload, so every offload spends a third of a charge and a bee must plan when to offload
# and when to recharge; windows in steps keep long horizons hard (docs/presets.md).
extends: default.yaml

flowers:
  window_steps: [4, 20]

bee:
  energy_max: 60
  capacity: 30
  cost:
    offload: 20
