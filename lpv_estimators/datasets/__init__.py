"""Demonstration data sets: LASA handwriting shapes and task sequences made of them."""

from ._lasa import lasa_shape_names, load_lasa
from ._poses import make_lasa_pose_sequence
from ._sequences import make_lasa_sequence

__all__ = ["lasa_shape_names", "load_lasa", "make_lasa_pose_sequence", "make_lasa_sequence"]
