# Algorithm 1 per task:  python recipes/index_inference.py task=FetchMovingCom [seed=0]
task: FetchMovingObstacle
encoder: .cache/perception/bbox/bbox_encoder.pt   # recipes/train_bbox_encoder.py writes it
episodes: 10           # per phase, batched envs (the authors: 10)
steps: 50              # per episode, reset frame included: 51 frames (the authors)
threshold: 0.8         # presence threshold delta (paper Algorithm 1)
seed: 0
threads: 1
regions_episodes: 5    # random-action episodes for the obstacle regions (eq. 11-12); 0: skip
out: .cache/perception/index/${task}.json          # git-ignored; read by SlotsToBoxes.from_index_file
hydra:
  run:
    dir: .cache/perception/index/.hydra
  output_subdir: null
  job:
    chdir: false
