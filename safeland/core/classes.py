"""The 20 unified semantic classes of SafeLand, their palette and the class sets the method uses."""

from __future__ import annotations

from enum import IntEnum

import numpy as np
import numpy.typing as npt

__all__ = [
    "CLASS_NAMES",
    "DEFAULT_SAFE_CLASSES",
    "DYNAMIC_CLASSES",
    "NUM_CLASSES",
    "PALETTE_RGB",
    "UNKNOWN",
    "UNKNOWN_RGB",
    "Cls",
    "class_id",
    "colorize",
]

#: Class names in the paper's order; the index is the class id (0..19).
CLASS_NAMES: tuple[str, ...] = (
    "road",
    "dirt",
    "gravel",
    "rock",
    "grass",
    "vegetation",
    "tree",
    "obstacle",
    "animal",
    "person",
    "bicycle",
    "vehicle",
    "water",
    "boat",
    "wall",
    "roof",
    "sky",
    "drone",
    "train_track",
    "background",
)
NUM_CLASSES = len(CLASS_NAMES)

#: Filtered-map value of a cell without enough evidence; never safe.
UNKNOWN = 255


class Cls(IntEnum):
    """Class ids by name, for code that names a class (`Cls.PERSON`)."""

    ROAD = 0
    DIRT = 1
    GRAVEL = 2
    ROCK = 3
    GRASS = 4
    VEGETATION = 5
    TREE = 6
    OBSTACLE = 7
    ANIMAL = 8
    PERSON = 9
    BICYCLE = 10
    VEHICLE = 11
    WATER = 12
    BOAT = 13
    WALL = 14
    ROOF = 15
    SKY = 16
    DRONE = 17
    TRAIN_TRACK = 18
    BACKGROUND = 19


#: Default ranked safe set: earlier classes win clearance ties.
DEFAULT_SAFE_CLASSES: tuple[int, ...] = (Cls.GRASS, Cls.GRAVEL)
#: Non-cooperative, moving obstacles that pause or abort a descent.
DYNAMIC_CLASSES: tuple[int, ...] = (Cls.PERSON, Cls.ANIMAL, Cls.BICYCLE, Cls.VEHICLE, Cls.DRONE)

#: One distinct RGB colour per class, shape (20, 3) uint8.
PALETTE_RGB: npt.NDArray[np.uint8] = np.array(
    [
        (128, 64, 128),  # road
        (150, 110, 60),  # dirt
        (190, 180, 160),  # gravel
        (110, 110, 110),  # rock
        (60, 200, 60),  # grass
        (120, 160, 40),  # vegetation
        (20, 100, 20),  # tree
        (250, 170, 30),  # obstacle
        (200, 120, 220),  # animal
        (255, 0, 0),  # person
        (255, 0, 200),  # bicycle
        (0, 60, 255),  # vehicle
        (40, 140, 220),  # water
        (0, 210, 210),  # boat
        (160, 80, 60),  # wall
        (230, 120, 100),  # roof
        (150, 220, 255),  # sky
        (255, 255, 0),  # drone
        (90, 60, 100),  # train_track
        (30, 30, 30),  # background
    ],
    dtype=np.uint8,
)
#: Colour of UNKNOWN cells.
UNKNOWN_RGB = (0, 0, 0)


def class_id(name: str) -> int:
    """Return the id of a class given its name (case-insensitive).

    Raises:
        ValueError: the name is not one of the 20 classes.
    """
    key = name.strip().lower()
    try:
        return CLASS_NAMES.index(key)
    except ValueError:
        raise ValueError(
            f"unknown class {name!r}; expected one of {', '.join(CLASS_NAMES)}"
        ) from None


def colorize(class_ids: npt.NDArray[np.integer], alpha: int | None = None) -> npt.NDArray[np.uint8]:
    """Map a class-id array (UNKNOWN allowed) to RGB, or RGBA when `alpha` is given.

    UNKNOWN cells are black and, with RGBA, fully transparent.
    """
    lut = np.zeros((256, 4 if alpha is not None else 3), dtype=np.uint8)
    lut[:NUM_CLASSES, :3] = PALETTE_RGB
    lut[UNKNOWN, :3] = UNKNOWN_RGB
    if alpha is not None:
        lut[:NUM_CLASSES, 3] = alpha
        lut[UNKNOWN, 3] = 0
    return lut[np.asarray(class_ids, dtype=np.uint8)]
