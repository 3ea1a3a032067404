"""Evaluation: the paper's protocol over a dataset of ground-truth objects (``fancy123-eval``)."""
