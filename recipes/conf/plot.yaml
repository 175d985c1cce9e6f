# Fig. 8-style curves and Fig. 9-style bars from run folders:  python recipes/plot.py runs=[runs] out=docs/figures
runs: [runs]          # folders searched (recursively) for run folders (config.json + log/)
out: docs/figures
metric: test/success  # Fig. 8: the per-cycle test on target goals (deterministic, no collision criterion), as the authors' tester
extra_metrics: [train/success]  # more curves, one figure each: the exploration episodes' success (on HGG's goals)
tag: best             # eval-<tag>.json files for the bars
hydra:
  run:
    dir: ${out}/.hydra
  output_subdir: null
