# Tight energy: E_max = 60 lasts about 5 harvests or 55 idle steps, so a bee must recharge
# (a step without harvesting) every lap or so; windows in steps keep long horizons hard
# (docs/presets.md).
extends: default.yaml

flowers:
  window_steps: [4, 20]

bee:
  energy_max: 60
