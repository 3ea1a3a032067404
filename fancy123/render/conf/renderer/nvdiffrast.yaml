# NVIDIA nvdiffrast (CUDA); needs `pip install nvdiffrast` and a GPU.
name: nvdiffrast
