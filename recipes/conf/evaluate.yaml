# The paper's Fig. 9 protocol (paper Sec. VI-B; docs/design.md): python recipes/evaluate.py run_dir=runs/FetchPush/her/seed0
# or an exported policy: python recipes/evaluate.py task=FetchMovingObstacle policy=shipped (docs/agents.md)
defaults:
  - _self_
  - task: null       # policy=shipped: whose agent (bbhgg/agents/<Task>); with a folder: checked against it. task=<Task>
                     # selects the config group conf/task/<Task>.yaml (hydra needs the group here) and its name is used
  - override hydra/job_logging: stdout   # nothing of hydra's in the run folder (it may be missing, or training)
run_dir: null        # a run folder, or ...
policy: null         # ... a policy export's folder (recipes/export_policy.py), or `shipped` with task=<Task>
tag: best            # run_dir: best = the checkpoint with the highest training-test success; or latest, or a folder
                     # (best-000092: an earlier best, kept by train.py's keep_best)
actor: tested        # run_dir: the actor its checkpoint tested (the average for best_average), or live | average
episodes: 100
tolerances: [0, 2, 4]
eval_seed: null      # the test episodes' seed; null: 20261213 (test episodes differ from the training and the
seed: null           # training-test ones); seed is its older name (give one of the two)
video: null          # a .gif (or an .mp4, with imageio-ffmpeg) of the first video_episodes test episodes
video_episodes: 3
video_size: 256      # each view's height and width, pixels (the top camera and a side view)
hydra:
  run:
    dir: .
  output_subdir: null
