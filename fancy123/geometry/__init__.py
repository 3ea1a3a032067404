"""Geometry operators that know no enhancer: per-face Jacobians, the Poisson solve that turns
Jacobians back into vertex positions (Neural Jacobian Fields / APAP, SPEC section 4), and the
Laplacians of the smoothness term. CPU and CUDA through the same torch code."""
from .jacobians import JacobianOperator, SparseLinear, connected_components
from .laplacian import laplacian_energy, uniform_laplacian
from .poisson import PoissonError, PoissonSolver

__all__ = ["JacobianOperator", "PoissonError", "PoissonSolver", "SparseLinear", "connected_components", "laplacian_energy",
           "uniform_laplacian"]
