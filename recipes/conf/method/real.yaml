# Real: Bbox-HGG on simulator boxes (docs/design.md, "Methods"): HGG matching, a graph from the regions the obstacles always
# occupy over random-action rollouts (eq. 11-12), the state extension (eq. 13) and the collision penalty (eq. 14).
# Ablations as overrides: method.eta=-1|-3|-5|-10, method.state_extension=false, method.eta=-1 (no reward extension).
name: real
hgg: true
distance: graph
graph_obstacles: regions
state_extension: true
eta: -5.0          # the paper's ablation: -5 tests better than -3 (the authors' README used -3)
eta_warmup_cycles: 30  # cycles with eta = -1 before the penalty switches on (not in the paper; 0: off):
                       # without it the penalty stops the curriculum at the bar (docs/development.md)
