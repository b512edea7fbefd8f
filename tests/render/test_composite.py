"""Landmark dots on frames."""

import numpy as np

from render import draw_landmarks


def test_dots_land_on_the_pixels_of_their_points():
    # Pixel (row i, column j) covers [j, j+1) x [i, i+1): a point at (10.5, 20.5) is the
    # centre of pixel (20, 10), which takes the full colour; its 4-neighbours a blend.
    img = np.zeros((40, 30, 3), np.uint8)
    draw_landmarks(img, np.array([[10.5, 20.5]]), rgb=(200, 100, 50))
    assert tuple(img[20, 10]) == (200, 100, 50)
    assert 0 < img[19, 10, 0] < 200 and 0 < img[20, 11, 0] < 200
    assert img[18, 10].max() == 0 and img[20, 13].max() == 0  # nothing beyond the 3x3 stamp
    assert np.count_nonzero(img.any(axis=2)) == 9


def test_missing_and_off_frame_points_are_skipped():
    img = np.zeros((20, 20, 3), np.uint8)
    points = np.array([[np.nan, 5.0], [-3.0, 4.0], [25.0, 25.0], [0.2, 0.2], [19.9, 19.9]])
    draw_landmarks(img, points)
    # Only the two corner points draw, each its in-frame part of the stamp (4 pixels).
    assert np.count_nonzero(img.any(axis=2)) == 8
    assert img[0, 0].any() and img[19, 19].any()
