"""The ``camera_search`` enhancer: the input image's camera in the backbone's frame (SPEC section 4)."""
from .config import CameraSearchConfig
from .enhancer import camera_search_enhancer, find_input_camera
from .search import CameraEstimate, make_cameras, search_camera

__all__ = ["CameraEstimate", "CameraSearchConfig", "camera_search_enhancer", "find_input_camera", "make_cameras",
           "search_camera"]
