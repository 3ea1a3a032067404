import numpy as np

from fancy123.testing import marker_centroid, marker_mesh


def test_marker_mesh_caps_point_where_their_names_say():
    mesh = marker_mesh(subdivisions=3)
    mesh.validate()
    v, c = mesh.vertices, mesh.vertex_colors
    for name, axis in (("front", 2), ("top", 1), ("plus_x", 0)):
        centre = marker_centroid(v, c, name)
        assert np.argmax(np.abs(centre)) == axis and centre[axis] > 0.5, (name, centre)
    # the nub makes it asymmetric: +X reaches further than -X
    assert v[:, 0].max() > -v[:, 0].min() + 0.1
    # colours in 0-255 work too; a colour nobody has is an error
    assert np.allclose(marker_centroid(v, c * 255, "top"), marker_centroid(v, c, "top"))
    try:
        marker_centroid(v, c * 0 + 0.6, "front")
    except ValueError as exc:
        assert "front" in str(exc)
    else:
        raise AssertionError("expected ValueError")
