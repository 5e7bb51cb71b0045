"""Drivers: the one assembly of segmenter, map, spots and behaviour, and the loops that feed it
(live MAVLink, offline process / replay)."""
