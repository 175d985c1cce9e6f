# @package _global_
# The FetchDoubleObstacle result of docs/results.md: Bbox-HGG (method bbox_hgg) with every value that differs from the defaults.
#   python recipes/train.py benchmark=FetchDoubleObstacle seed=<k>
# Checkpoints: best = the best per-cycle test over the whole run; reached = the first test at the paper's line
# of the task (bbhgg.train.paper); latest = every cycle.
defaults:
  - override /task: FetchDoubleObstacle
  - override /method: bbox_hgg   # its values on this task: method_task/bbox_hgg_FetchDoubleObstacle.yaml

q_min: -50.0       # the authors' clip, -1 / (1 - gamma), whatever eta
threads: 1
eval_every: 2
eval_async: true   # the tests in a worker process while training goes on
max_cycles: 150    # the archived runs' budget
run_dir: runs/benchmark/FetchDoubleObstacle/${method.name}/seed${seed}
