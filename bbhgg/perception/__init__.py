"""Perception (paper Sec. V-B and V-C1): the object dataset, MONet and the BboxEncoder (index inference, Alg. 1, is in
:mod:`bbhgg.pipeline`)."""
from bbhgg.perception.bbox_encoder import (AUTHORS_BBOX, SMALL_BBOX, BboxEncoder, BboxEncoderConfig, crop,
                                           load_bbox_encoder, paste)
from bbhgg.perception.dataset import ObjectDataset, ObjectSceneRenderer, generate_dataset
from bbhgg.perception.monet import AUTHORS, SMALL, MONet, MONetConfig, load_monet

__all__ = ["ObjectSceneRenderer", "ObjectDataset", "generate_dataset", "MONet", "MONetConfig", "SMALL", "AUTHORS",
           "load_monet", "BboxEncoder", "BboxEncoderConfig", "SMALL_BBOX", "AUTHORS_BBOX", "crop", "paste",
           "load_bbox_encoder"]
