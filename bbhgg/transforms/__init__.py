"""TorchRL transforms of bbhgg (goal generation at reset; state extension and reward come with issue 4)."""
from bbhgg.transforms.goal import HGGGoalTransform

__all__ = ["HGGGoalTransform"]
