# The paper's Fig. 9 protocol (paper Sec. VI-B; docs/design.md): python recipes/evaluate.py run_dir=runs/FetchPush/her/seed0
run_dir: ???
tag: best            # best = the checkpoint with the highest training-test success; or latest, or a folder
                     # (best-000092: an earlier best, kept by train.py's keep_best)
episodes: 100
tolerances: [0, 2, 4]
seed: 20261213       # test episodes differ from the training and the training-test ones
hydra:
  run:
    dir: ${run_dir}/.hydra
  output_subdir: null
