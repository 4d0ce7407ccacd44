"""Walls (analytic and triangle meshes), prescribed motion and recoater/bed builders."""
