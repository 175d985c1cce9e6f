"""The small trained BboxEncoder and per-task slot indices shipped with the package (``assets/PROVENANCE.md``).

``method=bbox_hgg`` reads them when ``method.encoder`` and ``method.index_dir`` are ``null``, so a fresh clone
trains Bbox-HGG without running the perception pipeline first.

Examples:
    >>> from bbhgg.perception.shipped import SHIPPED_ENCODER, shipped_index
    >>> SHIPPED_ENCODER.name, shipped_index("FetchMovingObstacle").name
    ('bbox_encoder.pt', 'FetchMovingObstacle.json')
"""
from __future__ import annotations

from pathlib import Path

__all__ = ["SHIPPED_DIR", "SHIPPED_ENCODER", "SHIPPED_ENCODER_SHA256", "SHIPPED_INDEX_DIR", "shipped_index"]

SHIPPED_DIR = Path(__file__).parent / "assets"
SHIPPED_ENCODER = SHIPPED_DIR / "bbox_encoder.pt"
#: The SHA-256 of :data:`SHIPPED_ENCODER` (``assets/PROVENANCE.md``), checked whenever it is loaded.
SHIPPED_ENCODER_SHA256 = "31c8d18d519916823090a87a379885cb1e7815203e0b909eb68f60829f9cf8c6"
SHIPPED_INDEX_DIR = SHIPPED_DIR / "index"


def shipped_index(task: str) -> Path:
    """The shipped index-inference result of ``task`` (made with :data:`SHIPPED_ENCODER`)."""
    return SHIPPED_INDEX_DIR / f"{task}.json"
