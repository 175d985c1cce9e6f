# @package _global_
# An exponential average of the actor over about 5 cycles (250 groups of updates at 50 episodes per cycle; one update
# per group, with the target networks' soft update), tested on the same episodes as the live actor at every per-cycle
# test and checkpointed as best_average / reached_average (bbhgg.train.averaging.ActorAverage; not in the paper).
# Collection and the updates use the live actor: the run learns exactly what it learns without it.
#   python recipes/train.py benchmark=FetchMovingObstacle average=five_cycles seed=<k>
#   python recipes/evaluate.py run_dir=<run> tag=best_average      # the average's best checkpoint
average_cycles: 5
