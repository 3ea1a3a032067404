"""Chamfer distance and F-score on the bundled scanned object."""
import numpy as np
import pytest
import torch

from fancy123.io import load_gso_object
from fancy123.metrics import geometry
from fancy123.metrics.geometry import (chamfer_distance, fscore, geometry_metrics, normalize_to_cube,
                                       sample_surface)
from fancy123.state import Mesh

N = 50_000  # fewer points than the protocol's 100k keeps the tests quick


@pytest.fixture(scope="module")
def lion(example_object):
    return load_gso_object(example_object)


def test_mesh_against_itself(lion):
    m = geometry_metrics(lion, lion)  # protocol defaults: 100k points
    assert 0 < m["cd"] < 1e-4  # independent samplings, so not exactly 0
    assert m["fscore"] == 1.0


def test_noisy_and_deformed_score_worse(lion):
    g = torch.Generator().manual_seed(0)
    base = geometry_metrics(lion, lion, n=N)
    noisy = lion.with_(vertices=lion.vertices + 0.02 * torch.randn(lion.vertices.shape, generator=g))
    squashed = lion.with_(vertices=lion.vertices * torch.tensor([1.0, 0.3, 1.0]))
    m_noisy = geometry_metrics(noisy, lion, n=N)
    m_squash = geometry_metrics(squashed, lion, n=N)
    assert base["cd"] < m_noisy["cd"] < m_squash["cd"]
    assert m_squash["fscore"] < 0.9


def test_normalisation_removes_translation_and_scale_only(lion):
    moved = lion.with_(vertices=lion.vertices * 3.7 + torch.tensor([5.0, -2.0, 1.0]))
    a = geometry_metrics(moved, lion, n=N)
    b = geometry_metrics(lion, lion, n=N)
    assert a["cd"] == pytest.approx(b["cd"], rel=1e-4)  # float32 rounding of the moved copy
    v = normalize_to_cube(moved.vertices.numpy())
    side = v.max(0) - v.min(0)
    assert side.max() == pytest.approx(2.0)
    assert np.allclose(v.max(0) + v.min(0), 0, atol=1e-9)  # box centred


def test_combined_equals_separate(lion):
    other = lion.with_(vertices=lion.vertices * torch.tensor([1.0, 0.6, 1.0]))
    m = geometry_metrics(other, lion, n=N, seed=3)
    assert m["cd"] == chamfer_distance(other, lion, n=N, seed=3)
    assert m["fscore"] == fscore(other, lion, n=N, seed=3)
    assert geometry_metrics(other, lion, n=N, seed=3) == m  # seeded: deterministic


def test_known_values_on_a_square_and_a_two_layer_square():
    """A 2x2 square against two such squares 0.5 apart. Each mesh is centred on its own box, so
    the layers sit at z = +-0.25 around the single square: every nearest distance is 0.25 (up
    to edge effects), hence squared CD = 2 * 0.25^2, plain-distance CD = 2 * 0.25, F@0.2 = 0,
    F@0.3 = 1."""
    sq = torch.tensor([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=torch.float32)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    one = Mesh(sq, faces)
    two = Mesh(torch.cat([sq, sq + torch.tensor([0, 0, 0.5])]), torch.cat([faces, faces + 4]))
    m = geometry_metrics(one, two, n=20_000)
    assert m["cd"] == pytest.approx(2 * 0.25 ** 2, rel=5e-3)
    assert m["fscore"] == 0.0
    assert fscore(one, two, threshold=0.3, n=20_000) == 1.0
    assert chamfer_distance(one, two, n=20_000, squared=False) == pytest.approx(0.5, rel=5e-3)
    swapped = Mesh(torch.cat([sq + torch.tensor([0, 0, 0.5]), sq]), torch.cat([faces, faces + 4]))
    assert chamfer_distance(two, swapped, n=20_000) < 1e-3  # same surface, other vertex order


def test_sampler_is_area_weighted_and_on_surface():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 0], [0, 3, 0]], dtype=np.float64)
    f = np.array([[0, 1, 2], [0, 3, 4]])  # areas 0.5 and 4.5 (the big one contains the small)
    pts = sample_surface(v, f, 100_000, np.random.default_rng(0))
    assert np.allclose(pts[:, 2], 0)
    assert (pts[:, :2] >= -1e-12).all() and (pts[:, 0] + pts[:, 1] <= 3 + 1e-9).all()
    # uniform over the union of areas 0.5 + 4.5 sampled as 0.5/5 + 4.5/5: the small triangle
    # region holds its own samples plus its share of the big one's -> density ratio check
    inside_small = (pts[:, 0] + pts[:, 1] <= 1).mean()
    assert inside_small == pytest.approx(0.1 + 0.9 * (0.5 / 4.5), abs=0.005)


def test_degenerate_meshes_raise():
    pt = Mesh(torch.zeros(3, 3), torch.tensor([[0, 1, 2]]))
    with pytest.raises(ValueError, match="bounding box is a point"):
        chamfer_distance(pt, pt, n=10)


def test_metric_registry():
    assert set(geometry.METRICS) == {"cd", "fscore"}
    assert all(f.kind == "geometry" for f in geometry.METRICS.values())
