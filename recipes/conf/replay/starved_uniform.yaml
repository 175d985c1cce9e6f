# @package _global_
# Energy-based prioritisation that still learns from a parked policy's episodes (bbhgg.train.schedules.EnergyShare;
# not in the paper): a uniform share of 0.2 in the episode draws, from the cycle after the first one whose new
# episodes were drawn below a quarter of their buffer share (train/energy_newest_ratio), then for good.
#   python recipes/train.py benchmark=FetchMovingObstacle replay=starved_uniform seed=<k>
energy_uniform: 0.2
energy_uniform_below: 0.25
