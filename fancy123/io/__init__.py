"""Reading and writing meshes and images."""
from .atomic import atomic_write  # noqa: F401
from .mesh import load_mesh, save_mesh, load_gso_object, normalize_mesh  # noqa: F401
