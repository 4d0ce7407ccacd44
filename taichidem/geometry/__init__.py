"""Walls (analytic and triangle meshes), prescribed motion and recoater/bed builders."""
from .walls import Wall, WallPlane, WallBox, WallCylinder
from .mesh import WallMesh
from .motion import (Pose, Motion, MotionStatic, MotionLinear, MotionRotation, MotionCompose, MotionSequence,
                     MotionFunction, return_stroke, roller_motion, rotation_matrix)
from . import builders

__all__ = ["Wall", "WallPlane", "WallBox", "WallCylinder", "WallMesh", "Pose", "Motion", "MotionStatic", "MotionLinear",
           "MotionRotation", "MotionCompose", "MotionSequence", "MotionFunction", "return_stroke",
           "roller_motion", "rotation_matrix", "builders"]
