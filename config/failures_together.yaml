# Simultaneous failures: half the bees fail in one step, leaving about 50 orphans at once for
# the five left; windows in steps keep long horizons hard (docs/presets.md).
extends: default.yaml

flowers:
  window_steps: [4, 20]

failures:
  fraction: 0.5
  together: true
