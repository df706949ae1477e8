"""Perception: the image2scan (I2S) network, its training, evaluation and deployment."""
