# HER: the env's own goals, plain -1/0 reward (docs/design.md, "Methods")
name: her
hgg: false
distance: euclidean
graph_grid: 100
graph_obstacles: reset
state_extension: false
eta: -1.0
