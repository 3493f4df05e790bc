"""Shared test helpers."""
import numpy as np
import pytest


@pytest.fixture
def assert_drawn():
    """A check that a PNG figure holds a drawing, not only bytes: at least ``min_px`` pixels
    each way, more than ``min_ink`` of its pixels off the background colour (the most common
    one) and at least ``colours`` distinct colours. A blank or one-colour image fails."""
    def check(path, min_px=200, min_ink=0.01, colours=3):
        from matplotlib.image import imread
        img = imread(str(path))
        assert img.ndim == 3 and min(img.shape[:2]) >= min_px, (path, img.shape)
        px = np.round(img[..., :3].reshape(-1, 3) * 255).astype(np.int64)
        codes = px[:, 0] * 65536 + px[:, 1] * 256 + px[:, 2]
        values, counts = np.unique(codes, return_counts=True)
        ink = 1.0 - counts.max() / codes.size
        assert ink > min_ink and len(values) >= colours, (path, ink, len(values))
        return ink
    return check
