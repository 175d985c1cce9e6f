"""TorchRL transforms of bbhgg: goal generation at reset, state extension (eq. 13), collision reward (eq. 14)."""
from bbhgg.transforms.goal import AssignedStartGoal, AssignmentTable, HGGGoalTransform
from bbhgg.transforms.reward import CollisionPenaltyReward
from bbhgg.transforms.state import ObstacleStateExtension

__all__ = ["HGGGoalTransform", "AssignedStartGoal", "AssignmentTable", "ObstacleStateExtension", "CollisionPenaltyReward"]
from bbhgg.transforms.perception import BboxEncoderTransform, SlotsToBoxes  # noqa: E402

__all__ += ["BboxEncoderTransform", "SlotsToBoxes"]
