"""Stereo data: file formats, datasets, the synthetic generator and augmentation.

`make_dataset(name, root, split, **kw)` builds any registered dataset; items are
dicts with `left`, `right` (float32 3 x H x W RGB in [0, 1]), `disparity` (float32
1 x H x W, positive, NaN = invalid), optional masks and `name`. See docs/data.md.
"""

from crl.data import (  # noqa: F401 -- register
    flyingthings3d, kitti2015, middlebury0506, middlebury2014, motorcycle, sanity, synthetic)
from crl.data.augment import Compose, DispNetAugment, RandomCrop, VerticalFlip
from crl.data.calibration import StereoCalibration
from crl.data.errors import StereoDataError
from crl.data.flyingthings3d import FlyingThings3D
from crl.data.kitti2015 import KITTI2015
from crl.data.kitti_png import read_kitti_disparity, write_kitti_disparity
from crl.data.middlebury0506 import Middlebury0506
from crl.data.middlebury2014 import Middlebury2014
from crl.data.mix import MixedDataset
from crl.data.motorcycle import Motorcycle, load_motorcycle
from crl.data.pfm import read_pfm, write_pfm
from crl.data.registry import dataset_names, make_dataset, register_dataset
from crl.data.synthetic import SceneOptions, SyntheticStereo

__all__ = [
    "Compose",
    "DispNetAugment",
    "FlyingThings3D",
    "KITTI2015",
    "Middlebury0506",
    "Middlebury2014",
    "MixedDataset",
    "Motorcycle",
    "RandomCrop",
    "SceneOptions",
    "StereoCalibration",
    "StereoDataError",
    "SyntheticStereo",
    "dataset_names",
    "load_motorcycle",
    "make_dataset",
    "read_kitti_disparity",
    "read_pfm",
    "register_dataset",
    "write_kitti_disparity",
    "write_pfm",
]
