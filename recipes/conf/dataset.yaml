# The object dataset of SPEC §6:  python recipes/generate_dataset.py [n=38400] [out=.cache/datasets/objects64]
n: 38400
size: 64
seed: 0
chunk: 1280
out: .cache/datasets/objects${size}   # outside git (.gitignore: /.cache/); rerun the same command to resume
hydra:
  run:
    dir: ${out}/.hydra
  output_subdir: null
