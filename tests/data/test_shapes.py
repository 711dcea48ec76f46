"""Closed goal curves from images, analytic shapes and point arrays (``mamp_jax.data.shapes``)."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from mamp_jax.data import (
    BUILTIN_IMAGE_NAMES,
    CONTOUR_SPEC_FORMS,
    SHAPE_NAMES,
    Contour,
    analytic_contour,
    assign_theta,
    builtin_image,
    builtin_names,
    contour_data_units,
    contour_from_image,
    contour_from_points,
    denormalize,
    load_contour_spec,
    order_contour,
    resample_closed,
    write_builtin_images,
)

MARGIN = 0.3
N_POINTS, N_PER_RING = 1000, 250
RINGS = (1, 2, 3, -1)


@pytest.fixture(scope="module")
def contours() -> dict[str, Contour]:
    """Every built-in image (``image:NAME``) and analytic shape (``shape:NAME``), loaded once."""
    loaded = {f"image:{name}": contour_from_image(builtin_image(name), name=name) for name in builtin_names()}
    loaded.update({f"shape:{name}": analytic_contour(name) for name in SHAPE_NAMES})
    return loaded


ALL = [f"image:{name}" for name in BUILTIN_IMAGE_NAMES] + [f"shape:{name}" for name in SHAPE_NAMES]


def _negatives_data(contour: Contour) -> np.ndarray:
    return denormalize(np.asarray(contour.negatives, np.float64), contour.x_min, contour.x_max)


def _signed_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _disc_image(center, radius=40, size=(200, 300)) -> np.ndarray:
    image = np.full((*size, 3), 255, np.uint8)
    cv2.circle(image, center, radius, (0, 0, 0), -1)
    return image


# ---------------------------------------------------------------------------------------- built-in images


def test_builtin_images_are_deterministic_dark_shapes_on_white():
    assert builtin_names() == BUILTIN_IMAGE_NAMES
    assert {"circle", "star", "heart", "hand", "key", "gear", "blob"} <= set(builtin_names())
    for name in builtin_names():
        image = builtin_image(name)
        assert image.shape == (400, 400, 3) and image.dtype == np.uint8
        np.testing.assert_array_equal(image, builtin_image(name))
        assert (image[0, 0] == 255).all() and (image[-1, -1] == 255).all(), name
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        assert 0.05 < (gray < 128).mean() < 0.6, name


def test_write_builtin_images_round_trips_through_png(tmp_path):
    paths = write_builtin_images(tmp_path / "images")
    assert [p.name for p in paths] == [f"{name}.png" for name in builtin_names()]
    for path, name in zip(paths, builtin_names()):
        np.testing.assert_array_equal(cv2.imread(str(path)), builtin_image(name))
    from_file, name = load_contour_spec(f"image:{paths[1]}")
    from_builtin, builtin = load_contour_spec(f"image:builtin/{builtin_names()[1]}")
    assert name == builtin == builtin_names()[1]
    for a, b in zip(from_file, from_builtin):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------------------- every contour


@pytest.mark.parametrize("key", ALL)
def test_contour_has_the_documented_shapes_and_lies_in_the_normalised_box(contours, key):
    c = contours[key]
    assert c.points.shape == (N_POINTS, 2) and c.points.dtype == np.float32
    assert c.theta.shape == (N_POINTS,) and c.theta.dtype == np.float32
    assert c.negatives.shape == (len(RINGS) * N_PER_RING, 2) and c.negatives.dtype == np.float32
    assert c.negative_ring.shape == (len(RINGS) * N_PER_RING,) and c.negative_ring.dtype == np.int32
    assert c.x_min.shape == c.x_max.shape == (2,) and (c.x_max > c.x_min).all()
    for array in c:
        assert np.isfinite(array).all()
    for ring in RINGS:
        assert (c.negative_ring == ring).sum() == N_PER_RING
    assert np.abs(c.negatives).max() <= 1 / (1 + MARGIN) + 1e-5  # the box is contour + negatives + margin
    assert np.abs(c.negatives).max() >= 1 / (1 + MARGIN) - 1e-5
    assert np.abs(c.points).max() <= 1 / (1 + MARGIN) + 1e-5  # the contour sits inside, with the margin


@pytest.mark.parametrize("key", ALL)
def test_contour_is_ordered_counter_clockwise_from_its_top_and_uniformly_resampled(contours, key):
    points = contour_data_units(contours[key])
    steps = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    perimeter = steps.sum()
    assert steps.max() < 2.0 * perimeter / N_POINTS  # no jumps (a chord is never longer than its arc)
    assert _signed_area(points) > 0
    assert points[0, 1] >= points[:, 1].max() - 1.5 * perimeter / N_POINTS  # starts at the topmost point
    np.testing.assert_allclose(contours[key].theta, assign_theta(N_POINTS), atol=1e-6)


@pytest.mark.parametrize("key", ALL)
def test_outer_negatives_lie_outside_inner_inside_and_rings_grow_outwards(contours, key):
    c = contours[key]
    polygon = contour_data_units(c).astype(np.float32).reshape(-1, 1, 2)
    negatives = _negatives_data(c)
    curve = cKDTree(resample_closed(contour_data_units(c), 8000))
    mean_distance = {}
    for ring in RINGS:
        ring_points = negatives[c.negative_ring == ring]
        side = np.array([cv2.pointPolygonTest(polygon, (float(x), float(y)), False) for x, y in ring_points])
        if ring > 0:
            assert (side < 0).all(), f"{key}: outer ring {ring} has points inside the contour"
        else:
            assert (side > 0).all(), f"{key}: inner ring {ring} has points outside the contour"
        mean_distance[ring] = curve.query(ring_points)[0].mean()
    assert 0 < mean_distance[1] < mean_distance[2] < mean_distance[3]
    assert mean_distance[-1] > 0
    if key.startswith("image:"):  # a 13x13 kernel grows/shrinks the shape by about 6 px each time
        np.testing.assert_allclose([mean_distance[k] for k in (1, 2, 3)], [6, 12, 18], rtol=0.25)
        assert 3 < mean_distance[-1] < 8


def test_contours_of_different_shapes_stack(contours):
    stacked = Contour(*[np.stack([getattr(c, field) for c in contours.values()]) for field in Contour._fields])
    assert stacked.points.shape == (len(ALL), N_POINTS, 2)
    per_shape = contour_data_units(stacked)
    for i, c in enumerate(contours.values()):
        np.testing.assert_allclose(per_shape[i], contour_data_units(c))


# ---------------------------------------------------------------------------------------- ordering, theta, resampling


def test_order_contour_restores_a_shuffled_circle(rng):
    n = 2000
    angle = 2 * np.pi * np.arange(n) / n
    circle = 3.0 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    shuffled = circle[rng.permutation(n)]
    order = order_contour(shuffled)
    assert order[0] == 0 and np.array_equal(np.sort(order), np.arange(n))
    path = shuffled[order]
    steps = np.linalg.norm(np.roll(path, -1, axis=0) - path, axis=1)
    spacing = 2 * np.pi * 3.0 / n
    assert steps.max() < 1.5 * spacing
    assert abs(steps.sum() / (2 * np.pi * 3.0) - 1) < 0.02
    turn = np.angle(np.exp(1j * np.diff(np.arctan2(path[:, 1], path[:, 0]))))  # consecutive angles follow
    np.testing.assert_allclose(np.abs(turn), 2 * np.pi / n, rtol=1e-6)
    assert len(np.unique(np.sign(turn))) == 1  # one way round
    assert np.array_equal(order_contour(shuffled), order)  # deterministic


def test_order_contour_repairs_points_skipped_at_a_sharp_tip():
    # The eroded star's pixel contour: the greedy traversal cuts across a tip and reaches the skipped points
    # only at the end, by long jumps; the repair puts them back between the two sides of the tip.
    gray = cv2.cvtColor(builtin_image("star"), cv2.COLOR_BGR2GRAY)
    _, mask = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    eroded = cv2.erode(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (13, 13)))
    (pixels,), _ = cv2.findContours(eroded, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    perimeter = cv2.arcLength(pixels, True)
    points = pixels.reshape(-1, 2).astype(np.float64)
    points = points[np.sort(np.unique(points, axis=0, return_index=True)[1])]
    lengths = {}
    for repair in (False, True):
        path = points[order_contour(points, repair=repair)]
        steps = np.linalg.norm(np.roll(path, -1, axis=0) - path, axis=1)
        lengths[repair] = steps.sum()
        assert (steps.max() < 5) == repair, (repair, steps.max())  # pixels: steps of 1 or 1.4 (3 at a 1 px tip)
    assert lengths[False] > 1.3 * perimeter
    assert abs(lengths[True] / perimeter - 1) < 0.02


def test_order_contour_orders_thousands_of_points_into_one_closed_path(rng):
    # (Speed is not asserted here: about 0.12 s for these 5000 points on the 2-core CPU.)
    angle = np.sort(rng.uniform(0, 2 * np.pi, 5000))
    blob = np.stack([np.cos(angle), np.sin(angle)], axis=1) * (1 + 0.2 * np.sin(5 * angle))[:, None]
    shuffle = rng.permutation(len(blob))
    order = order_contour(blob[shuffle])
    assert len(np.unique(order)) == len(blob)
    back = np.argsort(np.argsort(angle[shuffle][order]))  # rank of each visited point's angle
    steps = np.abs(np.diff(back))
    assert np.mean((steps == 1) | (steps == len(blob) - 1)) > 0.95  # neighbours in angle, one way round


def test_assign_theta_is_uniform_in_minus_pi_to_pi():
    theta = assign_theta(8)
    np.testing.assert_allclose(theta, -np.pi + np.pi / 4 * np.arange(8))
    assert theta.min() >= -np.pi and theta.max() < np.pi
    np.testing.assert_allclose(np.diff(assign_theta(1000)), 2 * np.pi / 1000)
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        assign_theta(0)


def test_resample_closed_spaces_points_evenly_around_the_closed_curve():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    points = resample_closed(square, 8)
    np.testing.assert_allclose(points, [[0, 0], [0.5, 0], [1, 0], [1, 0.5], [1, 1], [0.5, 1], [0, 1], [0, 0.5]])
    with pytest.raises(ValueError, match="no length"):
        resample_closed(np.ones((5, 2)), 8)
    with pytest.raises(ValueError, match="n must be an integer >= 3"):
        resample_closed(square, 2)


# ---------------------------------------------------------------------------------------- analytic shapes


def test_analytic_star_has_five_tips(contours):
    points = contour_data_units(contours["shape:star"])
    radius = np.linalg.norm(points, axis=1)  # the shape is centred on its centroid
    rising = np.diff(np.concatenate([radius, radius[:1]])) > 0
    turns = np.flatnonzero(rising != np.roll(rising, 1))
    assert len(turns) == 10  # 5 maxima (tips) and 5 minima
    assert (rising[turns] == False).sum() == 5  # noqa: E712 - maxima: rising turns to falling


def test_analytic_shapes_have_their_size_in_mm(contours):
    circle = contour_data_units(contours["shape:circle"])
    np.testing.assert_allclose(np.linalg.norm(circle, axis=1), 50.0, rtol=1e-3)
    for name in SHAPE_NAMES:
        width = np.ptp(contour_data_units(contours[f"shape:{name}"])[:, 0])
        assert 95 < width <= 100.01, name
    small = analytic_contour("circle", size=10.0, n_points=64, n_per_ring=16)
    assert small.points.shape == (64, 2) and small.negatives.shape == (64, 2)
    np.testing.assert_allclose(np.linalg.norm(contour_data_units(small), axis=1), 5.0, rtol=1e-2)


def test_analytic_negatives_are_scaled_copies(contours):
    c = contours["shape:triangle"]
    points, negatives = contour_data_units(c), _negatives_data(c)
    for ring, scale in ((1, 1.1), (2, 1.2), (3, 1.3), (-1, 0.85)):
        ring_points = negatives[c.negative_ring == ring]
        np.testing.assert_allclose(np.ptp(ring_points, axis=0), scale * np.ptp(points, axis=0), rtol=1e-2)


def test_contour_from_points_orders_and_checks_closure(rng):
    angle = 2 * np.pi * np.arange(300) / 300
    ellipse = np.stack([20 * np.cos(angle) + 5, 8 * np.sin(angle)], axis=1)
    c = contour_from_points(ellipse[rng.permutation(300)], n_points=200, n_per_ring=50)
    points = contour_data_units(c)
    np.testing.assert_allclose(((points[:, 0] - 5) / 20) ** 2 + (points[:, 1] / 8) ** 2, 1.0, atol=1e-3)
    closed_again = np.concatenate([ellipse, ellipse[:1]])  # a repeated first point is fine
    contour_from_points(closed_again, ordered=True)
    with pytest.raises(ValueError, match=r"arc: the contour is not closed: the step from point \d+ to point 0"):
        contour_from_points(ellipse[:200], ordered=True, name="arc")
    with pytest.raises(ValueError, match="arc: the contour is not closed"):
        contour_from_points(ellipse[:200][rng.permutation(200)], name="arc")
    with pytest.raises(ValueError, match="encloses no area"):
        line = np.stack([np.arange(30.0), 2 * np.arange(30.0)], axis=1)
        contour_from_points(np.concatenate([line, line[-2:0:-1]]), ordered=True)  # out and back: closed, flat
    with pytest.raises(ValueError, match="only 2 distinct point"):
        contour_from_points([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match=r"expected an array of shape \(n, 2\)"):
        contour_from_points(np.zeros((10, 3)))
    with pytest.raises(ValueError, match="non-finite value .* at point 4"):
        contour_from_points(np.where(np.arange(300)[:, None] == 4, np.nan, ellipse))
    with pytest.raises(ValueError, match="outer_scales must be finite, > 1 and increasing"):
        contour_from_points(ellipse, outer_scales=(1.2, 1.1))
    with pytest.raises(ValueError, match=r"inner_scales must be in \(0, 1\)"):
        contour_from_points(ellipse, inner_scales=(1.5,))


# ---------------------------------------------------------------------------------------- images


def test_image_y_axis_points_up():
    top = contour_data_units(contour_from_image(_disc_image((150, 50))))
    bottom = contour_from_image(_disc_image((150, 150)))
    assert top[:, 1].mean() > contour_data_units(bottom)[:, 1].mean()
    np.testing.assert_allclose(top.mean(axis=0), [150, 199 - 50], atol=0.5)  # (col, H - 1 - row)


def test_user_png_gray_and_transparent_images_load(tmp_path):
    image = _disc_image((150, 100))
    path = tmp_path / "disc.png"
    assert cv2.imwrite(str(path), image)
    from_file = contour_from_image(path)
    from_gray = contour_from_image(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    for a, b in zip(from_file, from_gray):
        np.testing.assert_array_equal(a, b)
    assert np.allclose(np.linalg.norm(contour_data_units(from_file) - [150, 99], axis=1), 40, atol=1.5)
    transparent = np.zeros((200, 300, 4), np.uint8)  # black but fully transparent background
    cv2.circle(transparent, (150, 100), 40, (0, 0, 0, 255), -1)
    assert cv2.imwrite(str(tmp_path / "alpha.png"), transparent)
    for a, b in zip(contour_from_image(str(tmp_path / "alpha.png")), from_file):
        np.testing.assert_array_equal(a, b)
    contour, name = load_contour_spec(f"image:{path}")
    assert name == "disc"


def test_shape_cut_by_the_image_border_still_gets_outer_rings_outside():
    c = contour_from_image(_disc_image((20, 100), radius=60))
    negatives = _negatives_data(c)
    assert negatives[c.negative_ring == 3][:, 0].min() < -10  # the rings go past the image's left edge
    polygon = contour_data_units(c).astype(np.float32).reshape(-1, 1, 2)
    outer = negatives[c.negative_ring > 0]
    assert all(cv2.pointPolygonTest(polygon, (float(x), float(y)), False) < 0 for x, y in outer)


def test_image_star_has_five_tips(contours):
    points = contour_data_units(contours["image:star"])
    radius = np.linalg.norm(points - points.mean(axis=0), axis=1)
    smooth = np.convolve(np.concatenate([radius[-10:], radius, radius[:10]]), np.ones(21) / 21, "valid")
    is_max = (smooth > np.roll(smooth, 1)) & (smooth >= np.roll(smooth, -1)) & (smooth > np.median(smooth))
    assert is_max.sum() == 5


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((50, 50), np.float64), r"pic: expected a uint8 image \(values 0\.\.255\), got dtype float64"),
        (np.zeros((50, 50, 2), np.uint8), r"pic: expected an image of shape \(H, W\), \(H, W, 3\) or \(H, W, 4\)"),
        (np.zeros((0, 5), np.uint8), r"pic: empty image \(shape \(0, 5\)\)"),
        (np.full((50, 50), 7, np.uint8), r"pic: blank image \(every pixel is 7\)"),
        (np.array(3, np.uint8), r"pic: expected an image of shape"),
    ],
)
def test_bad_image_arrays_raise_a_named_value_error(image, message):
    with pytest.raises(ValueError, match=message):
        contour_from_image(image, name="pic")


def test_bad_image_files_raise_a_named_value_error(tmp_path):
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.png: empty file \(0 bytes\)"):
        contour_from_image(tmp_path / "empty.png")
    with pytest.raises(ValueError, match="is a folder, not an image file"):
        contour_from_image(tmp_path)
    with pytest.raises(ValueError, match="n_points must be an integer >= 3, got 2"):
        contour_from_image(builtin_image("circle"), n_points=2)
    with pytest.raises(ValueError, match=r"workspace margin must be a finite number >= 0, got -1"):
        contour_from_image(builtin_image("circle"), margin=-1)


def test_shape_thinner_than_the_erosion_kernel_is_rejected():
    image = np.full((200, 200), 255, np.uint8)
    cv2.line(image, (20, 100), (180, 100), 0, thickness=6)
    with pytest.raises(ValueError, match="line: the shape is too thin for the 13x13 erosion kernel"):
        contour_from_image(image, name="line")


@pytest.mark.parametrize("seed", range(8))
def test_noise_images_load_or_raise_value_error(seed):
    rng = np.random.default_rng(seed)
    height, width = (int(v) for v in rng.integers(1, 160, size=2))
    kind = seed % 4
    if kind == 0:
        image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    elif kind == 1:
        image = ((rng.random((height, width)) < 0.03) * 255).astype(np.uint8)
    elif kind == 2:
        image = cv2.GaussianBlur(rng.integers(0, 256, (height, width), dtype=np.uint8), (0, 0), 1 + seed)
    else:
        image = np.full((height, width, 3), 255, np.uint8)
        for _ in range(5):
            center = tuple(int(v) for v in rng.integers(0, max(height, width), 2))
            cv2.circle(image, center, int(rng.integers(1, 60)), tuple(int(v) for v in rng.integers(0, 256, 3)), -1)
    try:
        contour = contour_from_image(image)
    except ValueError:
        return
    assert contour.points.shape == (N_POINTS, 2) and all(np.isfinite(a).all() for a in contour)


# ---------------------------------------------------------------------------------------- specs and import


def test_contour_specs_name_their_source():
    contour, name = load_contour_spec("shape:heart")
    assert name == "heart" and contour.points.shape == (N_POINTS, 2)
    contour, name = load_contour_spec(" image:builtin/gear ", n_points=100, n_per_ring=20)
    assert name == "gear" and contour.points.shape == (100, 2) and contour.negatives.shape == (80, 2)
    assert len(CONTOUR_SPEC_FORMS) == 3
    with pytest.raises(ValueError, match=r"bad contour spec 'img:x\.png'; valid forms: image:PATH"):
        load_contour_spec("img:x.png")
    with pytest.raises(ValueError, match="bad contour spec 'shape:'"):
        load_contour_spec("shape:")
    contour, name = load_contour_spec("shape:Star", n_points=100, n_per_ring=20)  # names match in any case
    assert name == "star" and contour.points.shape == (100, 2)
    with pytest.raises(ValueError, match=r"'shape:Stra': unknown analytic shape 'Stra'\. Did you mean 'star'\?"):
        load_contour_spec("shape:Stra")


def test_importing_the_package_does_not_import_opencv():
    code = "import mamp_jax, mamp_jax.data, sys; assert 'cv2' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
