# Why a run parks or collapses:  python recipes/diagnose.py run_dir=runs/FetchMovingObstacle/bbox_hgg/seed0
defaults:
  - _self_
  - override hydra/job_logging: stdout   # nothing of hydra's in the run folder (it may be training)
run_dir: ???
tags: null           # checkpoint tags or folders (latest, best, best-000092, ...); null: every kept checkpoint folder
episodes: 100        # deterministic test episodes per checkpoint (the same ones for every checkpoint)
seed: 20261213       # their seed (the evaluation's)
batches: 20          # replay batches sampled to measure what HER and the energy sampler feed the updates
newest: null         # the newest episodes counted as "newest" (null: one cycle's, the run's episodes)
parked: 0.5          # a test is parked above this share of untouched episodes
drop: 0.3            # a test is collapsing at least this far below the best test before it
still_m: 0.01        # metres: a puck that moved less is untouched, a goal this close to the start is the start
target_test: false  # also play the episodes with the target actor (the Polyak-averaged one), beside the live actor
threads: 1
hydra:
  run:
    dir: .
  output_subdir: null
