# HGG: exploration goals from the matching of eq. 3-4 with Euclidean distances (paper Sec. III-C)
name: hgg
hgg: true
distance: euclidean
hgg_c: 3.0
hgg_lipschitz: 5.0
hgg_value_weight: null   # null: the authors' (1 - gamma) * max_dis / L; 1/L for the literal eq. 3
hgg_pool: 1000
hgg_noise: 0.05
hgg_stop: 0.3
graph_grid: 100
graph_obstacles: reset
state_extension: false
eta: -1.0
