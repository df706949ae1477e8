"""Datasets of calibrated RGB-D frames: the on-disk format, its reader and writer, and a sample scene."""

from agninav.data.format import Dataset, DatasetWriter, Frame, FrameInfo

__all__ = ["Dataset", "DatasetWriter", "Frame", "FrameInfo"]
