# HER: the env's own goals, plain -1/0 reward (SPEC §4)
name: her
hgg: false
distance: euclidean
