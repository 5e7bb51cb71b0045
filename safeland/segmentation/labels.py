"""Label tables: the real aerial datasets' class indices onto the 20 unified classes.

Two deliberate choices (see ``../shared/data/aerial/README.md``):

* Aeroscapes "vegetation" (9) lumps lawns and trees together. Mapping it to grass would teach that
  trees are landable; mapping it to vegetation would teach that lawns are not grass. It is
  **ignored** (255): grass vs tree is learned from TU Graz and the simulator's renders only, and the
  Aeroscapes evaluation does not score those pixels.
* Unlabeled / conflicting pixels (TU Graz 0 and 23) are ignored (255).

Other choices: Aeroscapes "construction" -> wall (the structure class; its roofs are not labelled
apart), TU Graz window / door -> wall, pool -> water, bald-tree -> tree, fence / fence-pole /
ar-marker -> obstacle.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Final

import numpy as np
import numpy.typing as npt

from safeland.core.classes import Cls
from safeland.core.errors import SegmentationError

__all__ = [
    "AEROSCAPES_NAMES",
    "AEROSCAPES_TO_SAFELAND",
    "DATASETS",
    "GRAZ_NAMES",
    "GRAZ_TO_SAFELAND",
    "IGNORE",
    "dataset_of",
    "label_lut",
    "map_labels",
]

#: Ignore index of training and evaluation (the same value as `classes.UNKNOWN`).
IGNORE: Final = 255

AEROSCAPES_NAMES: tuple[str, ...] = (
    "background",
    "person",
    "bike",
    "car",
    "drone",
    "boat",
    "animal",
    "obstacle",
    "construction",
    "vegetation",
    "road",
    "sky",
)

#: Aeroscapes index -> unified class id (or IGNORE).
AEROSCAPES_TO_SAFELAND: MappingProxyType[int, int] = MappingProxyType(
    {
        0: Cls.BACKGROUND,
        1: Cls.PERSON,
        2: Cls.BICYCLE,
        3: Cls.VEHICLE,
        4: Cls.DRONE,
        5: Cls.BOAT,
        6: Cls.ANIMAL,
        7: Cls.OBSTACLE,
        8: Cls.WALL,
        9: IGNORE,  # grass and trees together: cannot teach grass vs tree
        10: Cls.ROAD,
        11: Cls.SKY,
    }
)

GRAZ_NAMES: tuple[str, ...] = (
    "unlabeled",
    "paved-area",
    "dirt",
    "grass",
    "gravel",
    "water",
    "rocks",
    "pool",
    "vegetation",
    "roof",
    "wall",
    "window",
    "door",
    "fence",
    "fence-pole",
    "person",
    "dog",
    "car",
    "bicycle",
    "tree",
    "bald-tree",
    "ar-marker",
    "obstacle",
    "conflicting",
)

#: TU Graz Semantic Drone Dataset index -> unified class id (or IGNORE).
GRAZ_TO_SAFELAND: MappingProxyType[int, int] = MappingProxyType(
    {
        0: IGNORE,
        1: Cls.ROAD,
        2: Cls.DIRT,
        3: Cls.GRASS,
        4: Cls.GRAVEL,
        5: Cls.WATER,
        6: Cls.ROCK,
        7: Cls.WATER,
        8: Cls.VEGETATION,
        9: Cls.ROOF,
        10: Cls.WALL,
        11: Cls.WALL,
        12: Cls.WALL,
        13: Cls.OBSTACLE,
        14: Cls.OBSTACLE,
        15: Cls.PERSON,
        16: Cls.ANIMAL,
        17: Cls.VEHICLE,
        18: Cls.BICYCLE,
        19: Cls.TREE,
        20: Cls.TREE,
        21: Cls.OBSTACLE,
        22: Cls.OBSTACLE,
        23: IGNORE,
    }
)

#: dataset name -> (source class names, table); "safeland" is already in the unified ids.
DATASETS: Final = ("aeroscapes", "graz", "safeland")


def dataset_of(folder_name: str) -> str:
    """The dataset of an aerial folder from its name prefix (`aeroscapes_`, `graz_`, `safeland_`).

    Raises:
        SegmentationError: the prefix names no known dataset.
    """
    for name in DATASETS:
        if folder_name.lower().startswith(name + "_") or folder_name.lower() == name:
            return name
    raise SegmentationError(
        f"{folder_name}: cannot tell the dataset; folder names start with aeroscapes_, graz_ "
        "or safeland_ (unified ids)"
    )


def label_lut(dataset: str) -> npt.NDArray[np.uint8]:
    """A 256-entry lookup table: source label -> unified id; unknown source values -> IGNORE."""
    lut = np.full(256, IGNORE, dtype=np.uint8)
    if dataset == "aeroscapes":
        table: MappingProxyType[int, int] = AEROSCAPES_TO_SAFELAND
    elif dataset == "graz":
        table = GRAZ_TO_SAFELAND
    elif dataset == "safeland":
        lut[:20] = np.arange(20, dtype=np.uint8)
        return lut
    else:
        raise SegmentationError(
            f"unknown dataset {dataset!r}; expected one of {', '.join(DATASETS)}"
        )
    for src, dst in table.items():
        lut[src] = int(dst)
    return lut


def map_labels(labels: npt.NDArray[np.integer], dataset: str) -> npt.NDArray[np.uint8]:
    """Source label image (H, W) -> unified class ids (H, W) uint8, IGNORE where not scored.

    Raises:
        SegmentationError: not a 2-D integer image, or an unknown dataset.
    """
    arr = np.asarray(labels)
    if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.integer):
        raise SegmentationError(
            f"labels: expected a (H, W) integer image, got {arr.dtype} {arr.shape}"
        )
    if arr.size and (arr.min() < 0 or arr.max() > 255):
        raise SegmentationError("labels: values must be in 0..255")
    return label_lut(dataset)[arr.astype(np.uint8)]
