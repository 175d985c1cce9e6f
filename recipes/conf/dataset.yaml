# The object dataset of paper Table I:  python recipes/generate_dataset.py [n=38400] [out=.cache/datasets/objects64]
n: 38400
size: 64
seed: 0
chunk: 1280
# Deviations from Table I, off by default (bbhgg/perception/dataset.py, "Edge option"; docs/perception.md,
# "Next: the edge fix"): the probability that an object is placed touching or crossing a picture edge, and the
# largest rectangle half length (Table I: 0.25; 0.28 reaches past both edges, as FetchMovingCom's wall).
# Non-default values enter the folder's progress.json, so give such a dataset its own out=.
edge_fraction: 0.0
rect_max_half_length: 0.25
out: .cache/datasets/objects${size}   # outside git (.gitignore: /.cache/); rerun the same command to resume
hydra:
  run:
    dir: ${out}/.hydra
  output_subdir: null
