"""Demonstration data sets: the LASA handwriting data set."""

from ._lasa import lasa_shape_names, load_lasa

__all__ = ["lasa_shape_names", "load_lasa"]
