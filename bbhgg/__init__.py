"""bbhgg: Bbox-HGG as TorchRL components (envs, transforms, replay, perception, recipes)."""
__version__ = "0.1.0"
