# @package method
# Bbox-HGG's values on FetchDoubleObstacle (rl-zoo style: one file per method and task). Loaded whenever method=bbox_hgg and
# task=FetchDoubleObstacle (recipes/conf/train.yaml's defaults list), so benchmark=FetchDoubleObstacle with a baseline (method=hgg|ghgg|her)
# keeps that baseline's own penalty (none).
eta: -2.0
eta_final: -5.0          # a harsher penalty once eta -2 has held 45 cycles (not in the paper)
eta_final_after: 45
max_obstacle_distance: 1.0   # metres: caps an unseen puck's sentinel distance (not in the paper)
