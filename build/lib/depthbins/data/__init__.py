"""KITTI raw data: layout, calibration, Velodyne ground truth, splits, triplet dataset, DataModule,
and a synthetic generator that writes the same on-disk format."""

from depthbins.data.errors import DataError

__all__ = ["DataError"]
