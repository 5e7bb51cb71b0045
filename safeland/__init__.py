"""SafeLand: vision-based safe autonomous landing (pipeline core; no UI imports)."""

from __future__ import annotations

from .camera import PinholeCamera as PinholeCamera
from .classes import CLASS_NAMES as CLASS_NAMES
from .classes import NUM_CLASSES as NUM_CLASSES
from .classes import UNKNOWN as UNKNOWN
from .config import SafelandConfig as SafelandConfig
from .config import load_config as load_config
from .decision import Command as Command
from .decision import Decision as Decision
from .decision import Phase as Phase
from .errors import SafelandError as SafelandError
from .pipeline import Frame as Frame
from .pipeline import LandingPipeline as LandingPipeline
from .spots import LandingSpot as LandingSpot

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
