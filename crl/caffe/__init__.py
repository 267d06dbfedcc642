"""Caffe's binary `.caffemodel` files: reading and writing (torch-free), and loading them
into a CaffeNet built from the matching prototxt (`load_caffemodel`, needs torch)."""

from .caffemodel import CaffeModelError, read_caffemodel, write_caffemodel

__all__ = ["CaffeModelError", "read_caffemodel", "write_caffemodel"]
