"""Reading and writing Caffe's binary `.caffemodel` files (torch-free)."""

from .caffemodel import CaffeModelError, read_caffemodel, write_caffemodel

__all__ = ["CaffeModelError", "read_caffemodel", "write_caffemodel"]
