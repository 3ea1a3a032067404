# A mesh produced elsewhere plus its MV images, read as that tool writes them.
name: mesh
mesh: ???              # path of the mesh (OBJ/GLB/PLY)
views: null            # MV grid PNG, or a folder of per-view PNGs; null = none
convention: instantmesh
frame: convention      # convention: the file is in the backbone's frame; project: Y up, input on +Z
input: ${input}
input_res: ${input_res}
input_background_removal: ${input_background_removal}
