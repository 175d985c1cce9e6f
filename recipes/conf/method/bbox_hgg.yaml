# Bbox-HGG (docs/design.md, "Methods"): the Real method on boxes the BboxEncoder finds in the env's 64 x 64 top views:
# pixels -> BboxEncoderTransform -> SlotsToBoxes (index inference's slots, camera to metres; overwrites the
# simulator's boxes and collision flag) -> state extension (eq. 13) + collision penalty (eq. 14); the graph from
# the regions the encoder's obstacle slots always occupy over random-action rollouts (eq. 11-12).
# Reads a trained encoder and the task's slot indices: the shipped ones by default (method.encoder, method.index_dir
# for your own: recipes/train_monet.py, recipes/train_bbox_encoder.py, recipes/index_inference.py task=...).
# Ablations as overrides: method.eta=-1|-3|-5|-10, method.state_extension=false, method.eta=-1 (no reward extension).
name: bbox_hgg
hgg: true
distance: graph
graph_obstacles: regions
state_extension: true
eta: -5.0          # as Real (the paper: -5 tests better than -3; the authors' README used -2 for pixels)
eta_warmup_cycles: 30  # cycles with eta = -1 before the penalty switches on (not in the paper)
eta_after_hgg_stop: 0  # ... and until HGG's stop rule has fired (not in the paper)
eta_ramp_cycles: 20    # once on, eta goes from -1 to its value linearly over 20 cycles (not in the paper)
boxes: encoder
