"""The label mapping tables: Aeroscapes and TU Graz onto the 20 unified classes."""

from __future__ import annotations

import numpy as np
import pytest

from safeland.core.classes import NUM_CLASSES, Cls
from safeland.core.errors import SegmentationError
from safeland.segmentation.labels import (
    AEROSCAPES_NAMES,
    AEROSCAPES_TO_SAFELAND,
    GRAZ_NAMES,
    GRAZ_TO_SAFELAND,
    IGNORE,
    dataset_of,
    label_lut,
    map_labels,
)


def test_tables_cover_every_source_class_with_a_valid_target() -> None:
    assert set(AEROSCAPES_TO_SAFELAND) == set(range(len(AEROSCAPES_NAMES)))
    assert set(GRAZ_TO_SAFELAND) == set(range(len(GRAZ_NAMES)))
    for table in (AEROSCAPES_TO_SAFELAND, GRAZ_TO_SAFELAND):
        for dst in table.values():
            assert dst == IGNORE or 0 <= dst < NUM_CLASSES


@pytest.mark.parametrize(
    ("dataset", "name", "expected"),
    [
        ("aeroscapes", "person", Cls.PERSON),
        ("aeroscapes", "bike", Cls.BICYCLE),
        ("aeroscapes", "car", Cls.VEHICLE),
        ("aeroscapes", "drone", Cls.DRONE),
        ("aeroscapes", "road", Cls.ROAD),
        ("aeroscapes", "sky", Cls.SKY),
        ("aeroscapes", "background", Cls.BACKGROUND),
        ("aeroscapes", "vegetation", IGNORE),  # lawn and trees mixed: deliberately not scored
        ("graz", "unlabeled", IGNORE),
        ("graz", "conflicting", IGNORE),
        ("graz", "person", Cls.PERSON),
        ("graz", "dog", Cls.ANIMAL),
        ("graz", "grass", Cls.GRASS),
        ("graz", "gravel", Cls.GRAVEL),
        ("graz", "dirt", Cls.DIRT),
        ("graz", "paved-area", Cls.ROAD),
        ("graz", "tree", Cls.TREE),
        ("graz", "bald-tree", Cls.TREE),
        ("graz", "vegetation", Cls.VEGETATION),
        ("graz", "pool", Cls.WATER),
        ("graz", "roof", Cls.ROOF),
        ("graz", "bicycle", Cls.BICYCLE),
        ("graz", "car", Cls.VEHICLE),
    ],
)
def test_named_mappings(dataset: str, name: str, expected: int) -> None:
    names = AEROSCAPES_NAMES if dataset == "aeroscapes" else GRAZ_NAMES
    assert label_lut(dataset)[names.index(name)] == expected


def test_dynamic_classes_are_never_ignored_or_made_safe() -> None:
    # every source class that is a person, animal, vehicle or bicycle stays a dynamic class
    for table, names in (
        (AEROSCAPES_TO_SAFELAND, AEROSCAPES_NAMES),
        (GRAZ_TO_SAFELAND, GRAZ_NAMES),
    ):
        for src, dst in table.items():
            if names[src] in ("person", "dog", "animal", "car", "bike", "bicycle", "drone"):
                assert dst in (Cls.PERSON, Cls.ANIMAL, Cls.VEHICLE, Cls.BICYCLE, Cls.DRONE)
            if dst in (Cls.GRASS, Cls.GRAVEL):  # the default safe set comes only from these
                assert names[src] in ("grass", "gravel")


def test_map_labels_image_and_out_of_table_values() -> None:
    lab = np.array([[0, 1, 9], [10, 11, 200]], dtype=np.uint8)
    out = map_labels(lab, "aeroscapes")
    assert out.dtype == np.uint8
    assert out.tolist() == [[Cls.BACKGROUND, Cls.PERSON, IGNORE], [Cls.ROAD, Cls.SKY, IGNORE]]
    same = map_labels(np.array([[4, 19, 255]], dtype=np.uint8), "safeland")
    assert same.tolist() == [[4, 19, IGNORE]]


def test_dataset_from_folder_prefix() -> None:
    assert dataset_of("aeroscapes_seq7") == "aeroscapes"
    assert dataset_of("graz_seq5") == "graz"
    assert dataset_of("safeland_sim") == "safeland"
    with pytest.raises(SegmentationError, match="cannot tell the dataset"):
        dataset_of("cityscapes_x")


def test_bad_label_images() -> None:
    with pytest.raises(SegmentationError, match="integer image"):
        map_labels(np.zeros((4, 4, 3), np.uint8), "graz")
    with pytest.raises(SegmentationError, match="integer image"):
        map_labels(np.zeros((4, 4), np.float32), "graz")
    with pytest.raises(SegmentationError, match="unknown dataset"):
        map_labels(np.zeros((4, 4), np.uint8), "coco")
