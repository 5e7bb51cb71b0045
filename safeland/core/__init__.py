"""The pipeline core: classes, config, camera, geometry, errors, the segmenter protocol, the ground
map and its kernels, landing spots, decisions, events and `LandingPipeline`.

Imports numpy, scipy and numba only: never the UI, the simulator, the drivers or any I/O.
"""
