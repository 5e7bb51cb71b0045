"""`safeland train-segmenter`: training the shipped model on real frames and simulator renders."""
