# Fig. 8-style curves and Fig. 9-style bars from run folders:  python recipes/plot.py runs=[runs] out=docs/figures
runs: [runs]          # folders searched (recursively) for run folders (config.json + log/)
out: docs/figures
metric: train/success # Fig. 8 plots the training success (no collision criterion) per cycle
tag: best             # eval-<tag>.json files for the bars
hydra:
  run:
    dir: ${out}/.hydra
  output_subdir: null
