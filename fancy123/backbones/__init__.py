"""Built-in backbones: ``mesh`` (a mesh made elsewhere) and ``simulated`` (evaluation)."""
