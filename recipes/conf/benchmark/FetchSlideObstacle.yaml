# @package _global_
# The FetchSlideObstacle result of docs/results.md: Bbox-HGG (method bbox_hgg) with every value that differs from the defaults.
#   python recipes/train.py benchmark=FetchSlideObstacle seed=<k>
# Checkpoints: best = the best per-cycle test over the whole run; reached = the first test at the paper's line
# of the task (bbhgg.train.paper); latest = every cycle.
defaults:
  - override /task: FetchSlideObstacle
  - override /method: bbox_hgg   # its values on this task: method_task/bbox_hgg_FetchSlideObstacle.yaml

q_min: -50.0       # the authors' clip, -1 / (1 - gamma), whatever eta
threads: 1
eval_every: 2
eval_async: true   # the tests in a worker process while training goes on
max_cycles: 300    # half the paper's 600 (30 epochs x 20 cycles)
run_dir: runs/benchmark/FetchSlideObstacle/${method.name}/seed${seed}
