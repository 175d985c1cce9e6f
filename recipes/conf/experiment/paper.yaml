# @package _global_
# The paper's schedule (paper Appendix A-B): per epoch 20 cycles; per cycle one matching, 50 episodes, 20 updates each.
cycles: 20
episodes: 50
updates_per_episode: 20
warmup_steps: 10000
eval_episodes: 100
