# @package _global_
# The FetchPush sanity result of docs/development.md: HER on the paper's schedule (experiment paper), every per-cycle test.
#   python recipes/train.py benchmark=FetchPush seed=<k>
# Checkpoints: best = the best per-cycle test over the whole run; latest = every cycle (the paper draws no line
# for FetchPush, so no "reached").
defaults:
  - override /task: FetchPush
  - override /method: her

max_cycles: 80     # task epochs 4 x 20 cycles
run_dir: runs/benchmark/FetchPush/${method.name}/seed${seed}
