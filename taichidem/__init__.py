"""taichidem: discrete element method for powder spreading, on Taichi."""
__version__ = "0.1.0"
