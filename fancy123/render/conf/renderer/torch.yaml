# Differentiable rasteriser in torch with a numba triangle-id search (CPU; CUDA tensors work).
name: torch
