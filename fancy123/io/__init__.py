"""Reading and writing meshes and images."""
from .mesh import load_mesh, save_mesh, load_gso_object, normalize_mesh, atomic_write  # noqa: F401
