# Train and evaluate a method on a task:  python recipes/train.py benchmark=FetchMovingObstacle seed=1
# Every default is a field of bbhgg.train.config.ExperimentConfig (registered as train_schema); the groups below
# and this file hold only what they change.
defaults:
  - train_schema
  - task: FetchPush
  - method: her
  - learner: ddpg
  - replay: null        # the energy-based prioritisation as in the paper, or replay/<option>.yaml
  - average: null       # test the live actor only, or average/<option>.yaml: an average of the actor beside it
  - _self_
  - experiment: paper   # an experiment preset overrides the values above
  - benchmark: null     # one named config per result (benchmark/<Task>.yaml) overrides everything above
  - optional method_task: ${method}_${task}   # last: a method's values on one task (method_task/<method>_<Task>.yaml)
  - override hydra/job_logging: stdout   # no <run_dir>/.hydra/train.log: the run folder is written only under its lock

run_dir: runs/${task.name}/${method.name}/seed${seed}

hydra:
  run:
    dir: .           # nothing of hydra's in the run folder: it is written only under its lock
  sweep:                 # --multirun: hydra's own files; every run still writes to its own run_dir
    dir: runs/.multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  output_subdir: null
  job:
    chdir: false
