"""Perception (SPEC §6): the object dataset; MONet, the BboxEncoder and index inference follow (issue 5)."""
from bbhgg.perception.dataset import ObjectDataset, ObjectSceneRenderer, generate_dataset

__all__ = ["ObjectSceneRenderer", "ObjectDataset", "generate_dataset"]
