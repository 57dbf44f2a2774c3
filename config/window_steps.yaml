# Windows of a fixed length in steps, whatever the horizon (docs/presets.md). With the
# default's fractions of T a window at T = 1000 holds 20-100 steps (several laps), so every
# flower gets easy; here every window holds 4-20 steps, the default's windows at T = 200.
extends: default.yaml

flowers:
  window_steps: [4, 20]
