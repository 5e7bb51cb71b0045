"""Segmentation backends behind one protocol (DESIGN step 1)."""

from __future__ import annotations

from .base import Segmentation, Segmenter
from .truth import TruthSegmenter, one_hot_downsample

__all__ = ["Segmentation", "Segmenter", "TruthSegmenter", "one_hot_downsample"]
