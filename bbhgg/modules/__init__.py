"""Networks and input normalisation for goal-conditioned DDPG (docs/design.md, "Learner")."""
from bbhgg.modules.device import PolicyOnDevice
from bbhgg.modules.networks import GoalActor, GoalCritic, make_actor_critic
from bbhgg.modules.normalizer import InputNormalizer, RunningNorm

__all__ = ["RunningNorm", "InputNormalizer", "GoalActor", "GoalCritic", "make_actor_critic", "PolicyOnDevice"]
