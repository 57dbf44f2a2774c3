# The learners' settings for the tiny world (config/tiny.yaml, T = 40): smoke runs, e.g.
#   bee-sim train --algo pg --config tiny --learners learners_tiny --set training.episodes=20
extends: learners.yaml

training:
  horizons: [40]           # the tiny world's T

hdrl:
  horizons: [40]
  finetune:
    horizons: [40]
