# The HGG paper's learner: DDPG (bbhgg.train.learner.DDPGLearner), the LearnerConfig defaults
name: ddpg
