# @package _global_
# The FetchDoubleObstacle result of docs/results.md: Bbox-HGG (method bbox_hgg) with every value that differs from the defaults.
#   python recipes/train.py benchmark=FetchDoubleObstacle seed=<k>
# Checkpoints: best = the best per-cycle test over the whole run; reached = the first test at the paper's line
# of the task (bbhgg.train.paper); latest = every cycle.
defaults:
  - override /task: FetchDoubleObstacle
  - override /method: bbox_hgg

method:
  eta: -2.0
  eta_final: -5.0          # a harsher penalty once eta -2 has held 45 cycles (not in the paper)
  eta_final_after: 45
  max_obstacle_distance: 1.0   # metres: caps an unseen puck's sentinel distance (not in the paper)
q_min: -50.0       # the authors' clip, -1 / (1 - gamma), whatever eta
threads: 1
eval_every: 2
eval_async: true   # the tests in a worker process while training goes on
max_cycles: 150    # the archived runs' budget
run_dir: runs/benchmark/FetchDoubleObstacle/${method.name}/seed${seed}
