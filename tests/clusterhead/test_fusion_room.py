"""The Bayes grids' room test (`fusion.inside_polygon_fn`, compiled) answers exactly as
`camnet.scene.point_in_polygon`: a point it moved across the wall would move the tables."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from camnet.polygons import point_in_polygon
from clusterhead.core.fusion import inside_polygon_fn


def _room(poly: np.ndarray):
    return SimpleNamespace(room=SimpleNamespace(boundary=poly))


def test_it_is_point_in_polygon_on_random_polygons_their_vertices_and_edges():
    rng = np.random.default_rng(19)
    for trial in range(120):
        poly = rng.uniform(-100.0, 100.0, (int(rng.integers(3, 9)), 2))
        if trial % 3 == 0:
            poly = np.round(poly)  # shared coordinates: horizontal and vertical edges
        pts = rng.uniform(-120.0, 120.0, (2000, 2))
        if trial % 2 == 0:
            pts = np.round(pts)  # points on the vertices' rows and columns
        pts = np.vstack([pts, poly, (poly + np.roll(poly, -1, axis=0)) / 2])
        np.testing.assert_array_equal(inside_polygon_fn(_room(poly))(pts), point_in_polygon(pts, poly))


def test_a_rectangle_room_keeps_its_inside_and_outside():
    inside = inside_polygon_fn(_room(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0], [0.0, 5.0]])))
    assert inside(np.array([[5.0, 2.5], [11.0, 2.5], [5.0, -1.0], [np.nan, 1.0]])).tolist() == [True, False, False,
                                                                                                 False]
