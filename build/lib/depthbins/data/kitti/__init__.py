"""KITTI raw layout: ``<root>/<date>/<date>_drive_<id>_sync/image_0{2,3}/data/<frame:010d>.<ext>``."""

from depthbins.data.kitti.calibration import CalibrationError, read_calib_file
from depthbins.data.kitti.layout import calib_dir, image_path, velodyne_path
from depthbins.data.kitti.splits import SplitEntry, read_split_file

__all__ = ["CalibrationError", "SplitEntry", "calib_dir", "image_path", "read_calib_file", "read_split_file", "velodyne_path"]
