"""Stages that run the lower layers together: object index inference (paper Algorithm 1) and encoder obstacle regions.

Index inference drives an env (:mod:`bbhgg.envs`) through the BboxEncoder transform (:mod:`bbhgg.transforms`) and
maps the boxes to obstacle regions (:mod:`bbhgg.graph`), so it sits above those packages rather than inside
:mod:`bbhgg.perception`, which stays free of env and transform imports (the layering is checked by
``tests/test_layering.py``).

Examples:
    >>> import numpy as np
    >>> from bbhgg.pipeline import infer_indices
    >>> a = np.zeros((100, 3, 2)); a[:, 0, 0] = np.linspace(-0.5, 0.5, 100)   # slot 0: a bar moving in both phases
    >>> b = a.copy(); b[:, 2] += [0.3, 0.1]                                     # slot 2: pushed by random actions
    >>> presence = np.tile([0.99, 0.05, 0.97], (100, 1))                        # slot 1: empty
    >>> infer_indices(a, presence, b).object_slot
    2
"""
from bbhgg.pipeline.index_inference import (IndexResult, encoder_obstacle_regions, group_slots, index_inference,
                                            infer_indices, slot_rollouts)

__all__ = ["IndexResult", "group_slots", "infer_indices", "slot_rollouts", "index_inference", "encoder_obstacle_regions"]
