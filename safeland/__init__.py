"""SafeLand: vision-based safe autonomous landing (pipeline core; no UI imports)."""

from __future__ import annotations

from safeland.core.camera import PinholeCamera as PinholeCamera
from safeland.core.classes import CLASS_NAMES as CLASS_NAMES
from safeland.core.classes import NUM_CLASSES as NUM_CLASSES
from safeland.core.classes import UNKNOWN as UNKNOWN
from safeland.core.config import SafelandConfig as SafelandConfig
from safeland.core.config import load_config as load_config
from safeland.core.decision import Command as Command
from safeland.core.decision import Decision as Decision
from safeland.core.decision import Phase as Phase
from safeland.core.errors import SafelandError as SafelandError
from safeland.core.pipeline import Frame as Frame
from safeland.core.pipeline import LandingPipeline as LandingPipeline
from safeland.core.spots import LandingSpot as LandingSpot

__version__ = "0.1.0"

__all__ = [
    "CLASS_NAMES",
    "NUM_CLASSES",
    "UNKNOWN",
    "Command",
    "Decision",
    "Frame",
    "LandingPipeline",
    "LandingSpot",
    "PinholeCamera",
    "Phase",
    "SafelandConfig",
    "SafelandError",
    "load_config",
    "__version__",
]
