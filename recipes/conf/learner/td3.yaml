# TD3 (bbhgg.train.learner.TD3Learner) on the same networks, normaliser and clips: not in the paper
name: td3
