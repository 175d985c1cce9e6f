# The paper's Fig. 9 protocol (paper Sec. VI-B; docs/design.md): python recipes/evaluate.py run_dir=runs/FetchPush/her/seed0
defaults:
  - _self_
  - override hydra/job_logging: stdout   # nothing of hydra's in the run folder (it may be missing, or training)
run_dir: ???
tag: best            # best = the checkpoint with the highest training-test success; or latest, or a folder
                     # (best-000092: an earlier best, kept by train.py's keep_best)
episodes: 100
tolerances: [0, 2, 4]
seed: 20261213       # test episodes differ from the training and the training-test ones
hydra:
  run:
    dir: .
  output_subdir: null
