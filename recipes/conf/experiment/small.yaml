# @package _global_
# A few-minute budget for the README's main command and smoke tests (not for results).
task:
  epochs: 1
cycles: 6
episodes: 20
updates_per_episode: 10
warmup_steps: 1000
eval_episodes: 20
buffer_episodes: 2000
run_dir: runs/small/${task.name}/${method.name}/seed${seed}
