# Real: Bbox-HGG on simulator boxes (docs/design.md, "Methods"): HGG matching, a graph from the regions the obstacles always
# occupy over random-action rollouts (eq. 11-12), the state extension (eq. 13) and the collision penalty (eq. 14).
# Ablations as overrides: method.eta=-1|-3|-5|-10, method.state_extension=false, method.eta=-1 (no reward extension).
name: real
hgg: true
distance: graph
graph_grid: 100
graph_obstacles: regions
regions_episodes: 5
regions_steps: 50
state_extension: true
max_obstacle_distance: null  # or a cap of the state extension's distances, metres (not in the paper); it matters
                             # for the encoder's boxes (bbox_hgg.yaml): the simulator's stay on the table's scale
eta: -5.0          # the paper's ablation: -5 tests better than -3 (the authors' README used -3)
eta_warmup_cycles: 30  # cycles with eta = -1 before the penalty switches on (not in the paper; 0: off):
                       # without it the penalty stops the curriculum at the bar (docs/results.md)
eta_after_hgg_stop: null  # or N: the penalty also waits N cycles after HGG's stop rule fired (bbox_hgg: 0, with eta_ramp_cycles: 20)
eta_ramp_cycles: 0     # once on, eta goes from -1 to its value linearly over this many cycles (0: a step)
eta_final: null        # or a harsher eta, stepped to once the penalty has been at eta for eta_final_after cycles
eta_final_after: 0
hgg_c: 3.0
hgg_lipschitz: 5.0
hgg_value_weight: null
hgg_pool: 1000
hgg_noise: 0.05
hgg_stop: 0.3
