# @package method
# Bbox-HGG's values on FetchMovingCom (rl-zoo style: one file per method and task). Loaded whenever method=bbox_hgg and
# task=FetchMovingCom (recipes/conf/train.yaml's defaults list), so benchmark=FetchMovingCom with a baseline (method=hgg|ghgg|her)
# keeps that baseline's own penalty (none).
eta: -2.0
