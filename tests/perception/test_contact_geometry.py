"""The contact estimator's batched box queries give, element by element, what the one-point queries give."""

import numpy as np

from autoinsert.fixture import PlateGeometry, ReceptacleGeometry
from autoinsert.perception.contact import _CLEAN_TOL, _clean, _exposed_many, _face_probe, boxes_in_frame


def _boxes():
    return boxes_in_frame(ReceptacleGeometry().boxes_in_receptacle()), boxes_in_frame(PlateGeometry().boxes_in_plate())


def test_distances_of_many_points_are_those_of_each_point_bit_for_bit():
    rng = np.random.default_rng(0)
    for boxes in _boxes():
        points = rng.uniform(-0.7, 0.7, size=(200, 3)) * np.array([1.0, 1.0, 0.1])
        many = boxes.distances_many(points)
        each = np.array([boxes.distances(p) for p in points])
        np.testing.assert_array_equal(many, each)
        assert many.shape == (200, len(boxes)) and np.all(many >= 0.0)


def _face_free(q, b, axis, sign, boxes, own):
    """The one-point test: a face point is exposed when the point just outside it touches no other box."""
    d = boxes.distances(b.world(_face_probe(q, b, axis, sign)))
    d[own] = np.inf
    return bool(np.min(d) > 1e-9)


def test_the_batched_exposure_test_decides_as_the_face_and_clean_tests_do():
    rng = np.random.default_rng(1)
    seen = set()
    for boxes in _boxes():
        for k, b in enumerate(boxes):
            features, expected = [], []
            for _ in range(40):
                q = rng.uniform(-1.0, 1.0, 3) * b.half
                axis, sign = int(rng.integers(3)), int(rng.choice((-1, 1)))
                q[axis] = sign * b.half[axis]
                features.append((q.copy(), (axis,), (sign,)))
                expected.append(_face_free(q, b, axis, sign, boxes, k))
                edge = q.copy()
                other = (axis + 1) % 3
                edge[other] = b.half[other]
                features.append((edge, (axis, other), (sign, 1)))
                expected.append(_clean(b.world(edge), boxes, k))
            assert _exposed_many(features, b, boxes, k) == expected
            seen.update(expected)
    assert seen == {True, False}  # covered points (a rail's foot on the floor) as well as exposed ones
    assert _CLEAN_TOL > 0
