"""Fuzzing the places where data enters: random and malformed arrays, files, specs and config values.

The property everywhere: the call returns well-formed output (finite arrays of the documented shapes and
dtypes) or raises ``ValueError``. Any other exception (IndexError, TypeError, ZeroDivisionError, ...) or a
silent NaN fails the test. Example counts are small so the file runs in well under a minute on 2 cores.
"""

from __future__ import annotations

import io
import os
import string

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mamp_jax.config import Config, field_names, parse_overrides, preset
from mamp_jax.data import (
    Dataset,
    kmeans_goals,
    load_files,
    load_spec,
    prepare,
    resample_arclength,
    smooth_spline,
    validate_demo,
    validate_demos,
)

# MAMP_FUZZ_EXAMPLES=5000 python -m pytest tests/data/test_fuzz.py fuzzes longer.
EXAMPLES = int(os.environ.get("MAMP_FUZZ_EXAMPLES", "100"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
# Tests that each run a k-means: fewer examples.
FUZZ_SLOW = settings(FUZZ, max_examples=max(1, EXAMPLES * 2 // 3))

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")  # overflow warnings are fine, crashes are not

# Any dtype numpy users hand over, any number of dimensions 0-4, sides 0-6 (0-size arrays included).
dtypes = st.one_of(hnp.floating_dtypes(), hnp.integer_dtypes(), hnp.unsigned_integer_dtypes(),
                   hnp.boolean_dtypes(), hnp.complex_number_dtypes())
any_array = hnp.arrays(dtypes, hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=6))
# Mostly well-formed demos (T, dim) with NaN/inf and extreme values allowed: the interesting cases.
demo_like = hnp.arrays(
    st.sampled_from([np.float64, np.float32]),
    st.tuples(st.integers(0, 12), st.integers(0, 3)),
    elements=st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32), st.floats(-1e3, 1e3, width=32),
                       st.integers(-5, 5).map(float)),
)
valid_demo = hnp.arrays(np.float64, st.tuples(st.integers(2, 12), st.integers(1, 2)), elements=st.integers(-5, 5))
garbage = st.one_of(st.none(), st.integers(), st.text(max_size=5), st.lists(st.text(max_size=2), max_size=3),
                    st.lists(st.lists(st.one_of(st.none(), st.floats(), st.text(max_size=1)), max_size=3),
                             max_size=3))


def _check_demo(demo, dim=None):
    assert isinstance(demo, np.ndarray) and demo.dtype == np.float64 and demo.ndim == 2
    assert demo.shape[0] >= 2 and 1 <= demo.shape[1] <= demo.shape[0]
    assert np.isfinite(demo).all()
    if dim is not None:
        assert demo.shape[1] == dim


def _check_dataset(dataset, n_demos, n_goals, window):
    assert isinstance(dataset, Dataset)
    n, T, dim = dataset.demos.shape
    assert n == n_demos and T >= window
    assert dataset.windows.shape == (n, T, window, dim)
    assert dataset.goals.shape == (n_goals, dim)
    for name in ("x_min", "x_max", "vel_min", "vel_max"):
        assert getattr(dataset, name).shape == (dim,), name
    for name in ("demos", "windows", "goals", "x_min", "x_max", "vel_min", "vel_max"):
        value = getattr(dataset, name)
        assert value.dtype == np.float32 and np.isfinite(value).all(), name
    assert dataset.lengths.shape == (n,) and dataset.lengths.dtype == np.int32
    assert (dataset.lengths >= window).all()
    assert dataset.goal_ids.shape == (n,) and set(dataset.goal_ids.tolist()) == set(range(n_goals))
    assert (dataset.x_max > dataset.x_min).all()
    assert np.abs(dataset.demos).max() <= 1.0


def _returns_or_value_error(call, check):
    try:
        result = call()
    except ValueError:
        event("ValueError")
        return None
    event("returned")
    check(result)
    return result


# ---------------------------------------------------------------- arrays


@FUZZ
@given(array=st.one_of(any_array, demo_like, garbage))
def test_validate_demo_accepts_only_finite_2d_numbers(array):
    _returns_or_value_error(lambda: validate_demo(array, "fuzz"), _check_demo)


@FUZZ
@given(demos=st.one_of(any_array, garbage, st.lists(st.one_of(demo_like, any_array), max_size=3)))
def test_validate_demos_returns_equal_dims_or_value_error(demos):
    def check(checked):
        assert isinstance(checked, list) and checked
        for demo in checked:
            _check_demo(demo, checked[0].shape[1])

    _returns_or_value_error(lambda: validate_demos(demos, "fuzz"), check)


settings_strategy = st.fixed_dictionaries({
    "n_goals": st.one_of(st.integers(-1, 3), st.just(1.5)),
    "window": st.integers(-1, 6),
    "margin": st.one_of(st.floats(-1, 2), st.just(float("nan")), st.just(float("inf"))),
    "resample": st.one_of(st.none(), st.integers(-1, 8)),
    "smoothing": st.one_of(st.just(0.0), st.floats(-1, 1), st.just(float("nan"))),
})


@FUZZ_SLOW
@given(demos=st.lists(st.one_of(demo_like, valid_demo), min_size=0, max_size=4), options=settings_strategy)
def test_prepare_returns_a_finite_dataset_or_value_error(demos, options):
    _returns_or_value_error(lambda: prepare(demos, source="fuzz", **options),
                            lambda d: _check_dataset(d, len(demos), options["n_goals"], options["window"]))


@FUZZ_SLOW
@given(demos=st.lists(hnp.arrays(np.float64, st.tuples(st.integers(2, 30), st.integers(1, 3)),
                                 elements=st.floats(-1e6, 1e6)), min_size=1, max_size=4),
       n_goals=st.integers(1, 3), window=st.integers(1, 4), resample=st.one_of(st.none(), st.integers(4, 20)),
       smoothing=st.sampled_from([0.0, 1e-3, 0.5]))
def test_prepare_on_valid_looking_demos(demos, n_goals, window, resample, smoothing):
    """Finite demos of the right layout: either a finite dataset or a ValueError (constant demo, ...)."""
    _returns_or_value_error(
        lambda: prepare(demos, n_goals=n_goals, window=window, resample=resample, smoothing=smoothing),
        lambda d: _check_dataset(d, len(demos), n_goals, window))


@FUZZ
@given(points=st.one_of(any_array, garbage, demo_like), n_goals=st.integers(-1, 4))
def test_kmeans_goals_returns_sorted_goals_or_value_error(points, n_goals):
    def check(result):
        centroids, labels = result
        assert centroids.shape == (n_goals, np.asarray(points).shape[1]) and np.isfinite(centroids).all()
        assert set(labels.tolist()) == set(range(n_goals))

    _returns_or_value_error(lambda: kmeans_goals(points, n_goals, n_init=2), check)


@FUZZ
@given(demo=hnp.arrays(np.float64, st.tuples(st.integers(2, 40), st.integers(1, 3)), elements=st.floats(-1e6, 1e6)),
       n_points=st.integers(-1, 50), smoothing=st.one_of(st.floats(-1, 10), st.just(float("nan"))))
def test_resample_and_smooth_keep_shape_and_finiteness(demo, n_points, smoothing):
    def check_resampled(out):
        assert out.shape == (n_points, demo.shape[1]) and np.isfinite(out).all()
        np.testing.assert_array_equal(out[[0, -1]], demo[[0, -1]])

    _returns_or_value_error(lambda: resample_arclength(demo, n_points), check_resampled)
    _returns_or_value_error(lambda: smooth_spline(demo, smoothing),
                            lambda out: out.shape == demo.shape and np.isfinite(out).all())


# ---------------------------------------------------------------- files


def _check_loaded(demos):
    assert isinstance(demos, list) and demos
    for demo in demos:
        _check_demo(demo, demos[0].shape[1])
        assert not (demo == demo[0]).all()


@FUZZ
@given(suffix=st.sampled_from([".npy", ".npz", ".csv"]), data=st.binary(max_size=300))
def test_load_files_on_random_bytes(tmp_path_factory, suffix, data):
    path = tmp_path_factory.mktemp("bytes") / f"fuzz{suffix}"
    path.write_bytes(data)
    _returns_or_value_error(lambda: load_files(str(path)), _check_loaded)


@FUZZ
@given(data=st.binary(max_size=200), suffix=st.sampled_from([".npy", ".npz"]),
       header=st.sampled_from([b"\x93NUMPY\x01\x00", b"\x93NUMPY\x02\x00", b"PK\x03\x04", b""]))
def test_load_files_on_files_with_a_valid_magic_number(tmp_path_factory, data, suffix, header):
    path = tmp_path_factory.mktemp("magic") / f"fuzz{suffix}"
    path.write_bytes(header + data)
    _returns_or_value_error(lambda: load_files(str(path)), _check_loaded)


@FUZZ
@given(array=st.one_of(any_array, demo_like), as_npz=st.booleans(), wrong_suffix=st.booleans())
def test_load_files_on_saved_arrays_of_any_dtype_and_shape(tmp_path_factory, array, as_npz, wrong_suffix):
    folder = tmp_path_factory.mktemp("arrays")
    buffer = io.BytesIO()
    if as_npz:
        np.savez(buffer, first=array, second=array[..., ::-1] if array.ndim else array)
    else:
        np.save(buffer, array)
    suffix = (".npy" if as_npz else ".npz") if wrong_suffix else (".npz" if as_npz else ".npy")
    path = folder / f"fuzz{suffix}"
    path.write_bytes(buffer.getvalue())
    _returns_or_value_error(lambda: load_files(str(path)), _check_loaded)


csv_text = st.text(alphabet="0123456789.,-+e \n#naifxydemo_\t;\r", max_size=120)


@FUZZ
@given(text=csv_text)
def test_load_files_on_random_csv_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("csv") / "fuzz.csv"
    path.write_text(text, encoding="utf-8")
    _returns_or_value_error(lambda: load_files(str(path)), _check_loaded)


@FUZZ
@given(rows=st.integers(1, 3).flatmap(lambda width: st.lists(st.lists(
    st.one_of(st.integers(-3, 3), st.integers(-3, 3), st.floats(width=32), st.sampled_from(["", "x", "nan", " 1e400"])),
    min_size=width, max_size=width), min_size=0, max_size=8)),
       header=st.sampled_from(["", "x,y\n", "demo,x,y\n", "demo_id,x\n", ",x,y\n", "# comment\n"]))
def test_load_files_on_csv_tables(tmp_path_factory, rows, header):
    path = tmp_path_factory.mktemp("table") / "fuzz.csv"
    path.write_text(header + "".join(",".join(str(v) for v in row) + "\n" for row in rows), encoding="utf-8")
    _returns_or_value_error(lambda: load_files(str(path)), _check_loaded)


# ---------------------------------------------------------------- specs and config


@FUZZ
@given(spec=st.text(alphabet=string.ascii_letters + string.digits + ":+#=&_.", max_size=30))
def test_load_spec_on_random_strings(spec):
    def check(result):
        demos, name = result
        assert isinstance(name, str)
        for demo in demos:
            _check_demo(demo)

    _returns_or_value_error(lambda: load_spec(spec), check)


config_values = st.one_of(st.none(), st.booleans(), st.integers(-3, 10**6), st.floats(allow_nan=True),
                          st.text(max_size=6), st.lists(st.integers(), max_size=2))


@FUZZ
@given(changes=st.dictionaries(st.one_of(st.sampled_from(field_names()), st.text(max_size=8)), config_values,
                               max_size=3))
def test_config_from_any_values_is_valid_or_value_error(changes):
    def check(config):
        assert isinstance(config, Config)
        hash(config)  # usable as a static jit argument

    _returns_or_value_error(lambda: Config.from_dict(changes), check)


@FUZZ
@given(items=st.lists(st.one_of(
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from(field_names()), st.text(max_size=6)),
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from(field_names()),
              st.sampled_from(["0", "-1", "1e9", "nan", "inf", "true", "2.5", ""])),
    st.text(max_size=10)), max_size=3))
def test_set_overrides_give_a_config_or_value_error(items):
    _returns_or_value_error(lambda: preset("tiny", "multi_condor").replace(**parse_overrides(items)),
                            lambda config: isinstance(config, Config))
