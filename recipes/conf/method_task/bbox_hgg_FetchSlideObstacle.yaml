# @package method
# Bbox-HGG's values on FetchSlideObstacle (rl-zoo style: one file per method and task). Loaded whenever method=bbox_hgg and
# task=FetchSlideObstacle (recipes/conf/train.yaml's defaults list), so benchmark=FetchSlideObstacle with a baseline (method=hgg|ghgg|her)
# keeps that baseline's own penalty (none).
eta: -2.0
