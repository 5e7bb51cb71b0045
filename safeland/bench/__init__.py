"""`safeland bench`: mapping, segmentation and recording I/O benchmarks."""
