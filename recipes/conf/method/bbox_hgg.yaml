# Bbox-HGG (docs/design.md, "Methods"): the Real method on boxes the BboxEncoder finds in the env's 64 x 64 top views:
# pixels -> BboxEncoderTransform -> SlotsToBoxes (index inference's slots, camera to metres; overwrites the
# simulator's boxes and collision flag) -> state extension (eq. 13) + collision penalty (eq. 14); the graph from
# the regions the encoder's obstacle slots always occupy over random-action rollouts (eq. 11-12).
# Reads a trained encoder and the task's slot indices: the shipped ones by default, or your own
# (recipes/train_monet.py, recipes/train_bbox_encoder.py, recipes/index_inference.py task=...).
# Ablations as overrides: method.eta=-1|-3|-5|-10, method.state_extension=false, method.eta=-1 (no reward extension).
name: bbox_hgg
hgg: true
distance: graph
graph_grid: 100
graph_obstacles: regions
regions_episodes: 5
regions_steps: 50
state_extension: true
max_obstacle_distance: null  # or a cap of the state extension's distances, metres (not in the paper): an unseen
                             # puck's ~140 m sentinel otherwise sets their normalisation (state_agreement.py)
eta: -5.0          # as Real (the paper: -5 tests better than -3; the authors' README used -2 for pixels)
eta_warmup_cycles: 30  # cycles with eta = -1 before the penalty switches on (not in the paper; 0: off):
                       # without it the penalty stops the curriculum at the bar (docs/results.md)
eta_after_hgg_stop: 0   # ... and until HGG's stop rule has fired (N: N cycles more; null: no such wait)
eta_ramp_cycles: 20     # once on, eta goes from -1 to its value linearly over 20 cycles (0: a step). A step at
                        # cycle 30 parked one seed of three in front of the bar; this ramp: 3 of 3 cross
                        # (the notebook: git show 2916dcd:docs/results.md)
eta_final: null         # or a harsher eta, stepped to once the penalty has been at eta for eta_final_after cycles
eta_final_after: 0      # (not in the paper): on FetchDoubleObstacle eta -2 keeps the push but leaves collisions
                        # cheap; -2, then -5 (as forks) met the paper on 2 seeds of 3 (git show 2916dcd:docs/results.md)
boxes: encoder
encoder: null      # null: the BboxEncoder shipped in bbhgg/perception/assets (PROVENANCE.md); or a
index_dir: null    # recipes/train_bbox_encoder.py output with its recipes/index_inference.py folder
hold_unseen: false # true: an unseen puck keeps its last seen box (not in the paper; FetchSlideObstacle's tall bar
                   # hides a puck pressed against it, and the penalty misses those contacts: collision_agreement.py)
box_heights: false # true: a box is the footprint of an object of the task's height whose silhouette the encoder
                   # found (not in the paper; the top view spreads a tall obstacle's top face outwards)
simulator_puck: false       # true: the puck's box from the simulator (its centre is in the observation anyway),
                            # only the obstacles from the encoder (not in the paper: an image loses a hidden puck)
simulator_collision: false  # true: the collision flag and penalty from the simulator's boxes, all else from the
                            # encoder's (a diagnostic ablation, not in the paper: is the flag what costs a task?)
hgg_c: 3.0
hgg_lipschitz: 5.0
hgg_value_weight: null
hgg_pool: 1000
hgg_noise: 0.05
hgg_stop: 0.3
