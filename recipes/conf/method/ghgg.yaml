# G-HGG: HGG with a graph distance built once from the obstacles' positions at reset, assumed static (docs/design.md, "Methods")
name: ghgg
hgg: true
distance: graph
graph_grid: 100
hgg_c: 3.0
hgg_lipschitz: 5.0
hgg_value_weight: null
hgg_pool: 1000
hgg_noise: 0.05
hgg_stop: 0.3
graph_obstacles: reset
state_extension: false
eta: -1.0
