# @package _global_
# The paper's schedule (paper Appendix A-B): per epoch 20 cycles; per cycle one matching, 50 episodes, 20 updates
# each; 10,000 warm-up steps; 100 test episodes. These are the ExperimentConfig defaults: nothing to change.
