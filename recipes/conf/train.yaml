# Train and evaluate a method on a task:  python recipes/train.py task=FetchPush method=hgg seed=1
defaults:
  - task: FetchPush
  - method: her
  - _self_
  - experiment: paper   # last: an experiment preset overrides the values above
  - override hydra/job_logging: stdout   # no <run_dir>/.hydra/train.log: the run folder is written only under its lock

seed: 0
batch_size: 256
gamma: 0.98
q_min: null      # null: min(eta, -1) / (1 - gamma); the authors' code clipped at -1 / (1 - gamma) = -50 whatever eta
lr_actor: 0.001
lr_critic: 0.001
tau: 0.05
action_l2: 1.0
hidden: 256
depth: 3
buffer_episodes: 10000
energy: true
energy_uniform: 0.0   # share of uniform episode draws mixed into the energy-based ones (0: the original)
energy_uniform_at_full_eta: false   # true: the share only once the penalty is at the method's full eta
energy_uniform_below: 0.0   # > 0: the share only from the cycle after one whose new episodes were drawn below this
                            # ratio of their buffer share (train/energy_newest_ratio: a parked policy), then for good
her_ratio: 0.8
explore_eps: 0.3
explore_sigma: 0.2
eval_every: 1    # test every this many cycles (and after the last)
eval_async: false  # true: the tests run in a worker process while training goes on (bbhgg.train.AsyncTester);
                   # each test's episodes then depend only on its weights and cycle, not on the tests before it
threads: 2
collector_workers: 1   # >1: TorchRL MultiSyncCollector over that many worker processes (HGG goals via a shared table)
device: cpu      # networks, replay storage and updates: cpu | cuda | cuda:<k> | auto (envs stay on the CPU)
resume: true
overwrite: false  # true: resume=false into a folder holding a run moves that run to <run_dir>.old-<UTC time>/ first (else refused)
save_replay: true
keep_best: 5     # the newest "best" checkpoints kept (best-<cycle>/, ~6 MB each): evaluate.py tag=best-000092
best_at_final_eta: false   # true: "best" only among the tests of cycles at the method's final eta (eta_final, else eta)
reach_line: null  # test success at N = 0, 2, 4 to reach, e.g. [0.8, 0.9, 0.9]; null: the paper's Bbox-HGG line of the task
                  # (bbhgg.train.paper); the first test that meets it is kept as reached-<cycle>/ (evaluate.py tag=reached)
stop_at_reach: false  # true: end the run once a test meets that line (a later start with false goes on)
fork_from: null   # a run folder (its latest checkpoint) or checkpoint folder to start this new run_dir from
max_cycles: null  # stop after this many cycles in all, before task.epochs x cycles (e.g. 152); a larger value resumes
max_cycles_after_hgg_stop: null  # stop n cycles after HGG's curriculum stopped (at cycle hgg_stop + n); a larger value resumes
run_dir: runs/${task.name}/${method.name}/seed${seed}
logger: csv       # csv | tensorboard | wandb | mlflow: the CSV under <run_dir>/log/ always, teed to the other (an extra)

hydra:
  run:
    dir: .           # nothing of hydra's in the run folder: it is written only under its lock
  sweep:                 # --multirun: hydra's own files; every run still writes to its own run_dir
    dir: runs/.multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  output_subdir: null
  job:
    chdir: false
