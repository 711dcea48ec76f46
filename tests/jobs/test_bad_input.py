"""Every way bad input enters (arrays, files, data specs, config, command line) and the error it gets.

``CASES`` is the one table: ``(case name, trigger(tmp_path), regex of the message)``. Each trigger must raise
``ValueError`` whose message matches the regex, i.e. names the input (file, spec, key, demo) and the problem.
The ``## Bad input`` table of ``docs/troubleshooting.md`` lists every case name (checked below). Nothing here trains.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from mamp_jax.cli import main
from mamp_jax.config import Config, parse_overrides, preset
from mamp_jax.data import (
    contour_from_image,
    contour_from_points,
    kmeans_goals,
    load_contour_spec,
    load_files,
    load_spec,
    prepare,
)
from mamp_jax.prepared import prepare_spec
from mamp_jax.run_cells import run_spec, select_cell_dataset

ROOT = Path(__file__).resolve().parents[2]
LAIR = Path("/work/shared/datasets/lair")
needs_lair = pytest.mark.skipif(not LAIR.is_dir(), reason="LAIR dataset folder not available")

T = np.linspace(0.0, 1.0, 20)
LINE = np.stack([T, 2 * T], axis=1)  # (20, 2), a good demo
OTHER = np.stack([T, 1 - T], axis=1) + 3.0  # another good demo with another end point
SAME_END = np.vstack([[[0.5, -1.0]], LINE[1:]])  # starts elsewhere, ends where LINE ends


def _npy(folder: Path, name: str, array) -> str:
    path = folder / name
    with open(path, "wb") as file:  # np.save(path) would append .npy to other suffixes
        np.save(file, np.asarray(array), allow_pickle=True)
    return str(path)


def _text(folder: Path, name: str, text: str) -> str:
    (folder / name).write_text(text)
    return str(folder / name)


def _bytes(folder: Path, name: str, data: bytes) -> str:
    (folder / name).write_bytes(data)
    return str(folder / name)


def _npz(folder: Path, name: str, **arrays) -> str:
    np.savez(folder / name, **arrays)
    return str(folder / name)


def _with(array, row, col, value):
    array = np.array(array, dtype=np.float64)
    array[row, col] = value
    return array


def _lair_plus_3d(d: Path):
    (d / "space").mkdir()
    _npy(d / "space", "a.npy", np.stack([T, T, T], 1))
    _npy(d / "space", "b.npy", np.stack([T, -T, T], 1))
    return load_spec(f"mix:files:{LAIR / 'two'}+files:{d / 'space'}")


def _png(folder: Path, name: str, image, truncate: int | None = None) -> str:
    import cv2

    ok, encoded = cv2.imencode(".png", np.asarray(image, dtype=np.uint8))
    assert ok
    return _bytes(folder, name, encoded.tobytes()[:truncate])


def _canvas(value: int = 255, size: int = 120) -> np.ndarray:
    return np.full((size, size), value, dtype=np.uint8)


def _with_square(image: np.ndarray, corner: int, side: int, value: int) -> np.ndarray:
    image = image.copy()
    image[corner:corner + side, corner:corner + side] = value
    return image


_ANGLE = 2 * np.pi * np.arange(300) / 300
ARC = 10.0 * np.stack([np.cos(_ANGLE), np.sin(_ANGLE)], axis=1)[:200]  # two thirds of a circle: not closed


def lair(case):
    return pytest.param(*case, marks=needs_lair, id=case[0])


def _zero_quaternion():
    demo = np.zeros((20, 7))
    demo[:, 0] = T
    demo[:, 3] = 1.0
    demo[4, 3] = 0.0
    return demo


CASES = [
    # ------------------------------------------------------------ demonstrations as arrays (prepare)
    ("nan-in-demo", lambda d: prepare([LINE, _with(LINE, 3, 1, np.nan)]),
     r"demos: demo 1: non-finite value \(NaN/inf\) at row 3"),
    ("inf-in-demo", lambda d: prepare([_with(LINE, 0, 0, np.inf)]), r"demos: demo 0: non-finite .* at row 0"),
    ("no-demos", lambda d: prepare([]), r"demos: no demonstrations"),
    ("empty-demo", lambda d: prepare([LINE, np.zeros((0, 2))]), r"demo 1: needs at least 2 points, got 0"),
    ("one-point-demo", lambda d: prepare([LINE[:1]]), r"demo 0: needs at least 2 points, got 1"),
    ("constant-demo", lambda d: prepare([LINE, np.ones((20, 2))]), r"demos: demo 1 does not move"),
    ("motion-below-float32-resolution", lambda d: prepare([LINE * 1e-300]), r"demo 0 does not move .*float32"),
    ("coordinates-too-large", lambda d: prepare([LINE * 1e300]), r"coordinates out of range on axis 0"),
    ("one-dimensional-demo", lambda d: prepare([np.arange(20.0)]),
     r"demo 0: expected a 2-D array \(T, dim\), got shape \(20,\)"),
    ("no-coordinate-columns", lambda d: prepare([np.zeros((20, 0))]), r"at least one coordinate column"),
    ("transposed-demo", lambda d: prepare([LINE.T]), r"demo 0: shape \(2, 20\) has more coordinates .* transposed"),
    ("mixed-dimensions", lambda d: prepare([LINE, np.ones((20, 3))]),
     r"demo 0 has dimension 2 but demo 1 has dimension 3"),
    ("single-array-instead-of-list", lambda d: prepare(LINE), r"got a single \(T, dim\) array; pass a list"),
    ("not-a-list-of-demos", lambda d: prepare(5), r"demos: expected a list of \(T, dim\) arrays, got int"),
    ("four-dimensional-batch", lambda d: prepare(np.zeros((2, 3, 20, 2))), r"got an array of shape \(2, 3, 20, 2\)"),
    ("non-numeric-demo", lambda d: prepare([[["a", "b"], ["c", "d"]]]), r"demo 0: not a numeric array"),
    ("complex-demo", lambda d: prepare([LINE + 1j]), r"demo 0: complex values"),
    ("goals-more-than-demos", lambda d: prepare([LINE, OTHER], n_goals=3),
     r"demos: cannot find more goals \(n_goals=3\) than demonstrations \(2\)"),
    ("goals-more-than-distinct-end-points", lambda d: prepare([LINE, SAME_END], n_goals=2),
     r"cannot find 2 goals \(n_goals\): only 1 distinct end points"),
    ("zero-goals", lambda d: prepare([LINE], n_goals=0), r"n_goals must be an integer >= 1, got 0"),
    ("demo-shorter-than-window", lambda d: prepare([LINE, OTHER[:4]], window=5),
     r"demos: demo 1 has 4 points, fewer than the training window \(window=5\)"),
    ("zero-window", lambda d: prepare([LINE], window=0), r"window must be an integer >= 1, got 0"),
    ("negative-workspace-margin-arg", lambda d: prepare([LINE], margin=-0.1),
     r"demos: workspace margin must be a finite number >= 0, got -0.1"),
    ("nan-workspace-margin", lambda d: prepare([LINE], margin=float("nan")), r"workspace margin .* got nan"),
    ("negative-smoothing", lambda d: prepare([LINE], smoothing=-1.0), r"smoothing must be a finite number >= 0"),
    ("smoothing-more-than-10-dims", lambda d: prepare([np.tile(LINE, (1, 6))], window=5, smoothing=0.1),
     r"smoothing works on at most 10 coordinates"),
    ("resample-below-2", lambda d: prepare([LINE], resample=1), r"resample must be None or an integer >= 2"),
    ("nan-end-points", lambda d: kmeans_goals(np.array([[0.0, np.nan], [1.0, 1.0]]), 1), r"end points: non-finite"),
    # ------------------------------------------------------------ files (files:PATTERN, load_files)
    ("missing-file", lambda d: load_files(str(d / "nope.npy")), r"nope\.npy: no such file or folder"),
    ("glob-matches-nothing", lambda d: load_files(str(d / "*.npy")), r"\*\.npy: no \.npy/\.npz/\.csv file matches"),
    ("glob-matches-only-unsupported-files", lambda d: (_text(d, "notes.txt", "1,2"), load_files(str(d / "*"))),
     r"matched only unsupported files: .*notes\.txt"),
    ("empty-folder", lambda d: load_files(str(d)), r"folder has no \.npy/\.npz/\.csv files"),
    ("empty-pattern", lambda d: load_files(""), r"files: empty path or pattern"),
    ("unsupported-file-type", lambda d: load_files(_text(d, "demo.txt", "1,2\n3,4\n")),
     r"demo\.txt: unsupported file type, expected one of \.npy, \.npz, \.csv"),
    ("corrupt-npy", lambda d: load_files(_bytes(d, "bad.npy", b"not an array")), r"bad\.npy: cannot read \.npy file"),
    ("pickled-npy", lambda d: load_files(_npy(d, "obj.npy", np.array([[1, None]], dtype=object))),
     r"obj\.npy: cannot read \.npy file \(Object arrays cannot be loaded"),
    ("npy-scalar", lambda d: load_files(_npy(d, "s.npy", 3.0)),
     r"s\.npy: expected an array of shape \(T, d\), \(1, T, d\) or \(n, T, d\), got \(\)"),
    ("npy-four-dimensional", lambda d: load_files(_npy(d, "w.npy", np.zeros((2, 10, 3, 4)))),
     r"w\.npy: expected an array of shape .* got \(2, 10, 3, 4\)"),
    ("npy-empty-batch", lambda d: load_files(_npy(d, "e.npy", np.zeros((0, 5, 2)))),
     r"e\.npy: holds no demonstrations \(shape \(0, 5, 2\)\)"),
    ("npy-3d-wrong-layout", lambda d: load_files(_npy(d, "nd.npy", np.stack([LINE.T, OTHER.T]))),
     r"nd\.npy \(demo 0\): shape \(2, 20\) has more coordinates \(20\) than points \(2\)"),
    ("npy-nan", lambda d: load_files(_npy(d, "h.npy", np.stack([LINE, _with(LINE, 4, 1, np.nan)]))),
     r"h\.npy \(demo 1\): non-finite value \(NaN/inf\) at row 4"),
    ("npy-strings", lambda d: load_files(_npy(d, "str.npy", np.array([["a", "b"], ["c", "d"]]))),
     r"str\.npy: not a numeric array"),
    ("npy-complex", lambda d: load_files(_npy(d, "c.npy", LINE + 1j)), r"c\.npy: complex values"),
    ("file-constant-demo", lambda d: load_files(_npy(d, "still.npy", np.ones((20, 2)))),
     r"still\.npy: the demonstration does not move \(all its 20 points are \[1\.0, 1\.0\]\)"),
    ("file-mixed-dimensions", lambda d: (_npy(d, "a.npy", LINE), _npy(d, "b.npy", np.ones((20, 3)) * T[:, None]),
                                         load_files(str(d))),
     r"dimension mismatch: .*a\.npy has dimension 2 but .*b\.npy has 3"),
    ("npz-no-arrays", lambda d: load_files(_npz(d, "none.npz")), r"none\.npz: \.npz file holds no arrays"),
    ("corrupt-npz", lambda d: load_files(_bytes(d, "z.npz", b"PK\x03\x04junk")), r"z\.npz: cannot read \.npz file"),
    ("npz-named-npy", lambda d: load_files(_bytes(d, "zip.npy", Path(_npz(d, "real.npz", a=LINE)).read_bytes())),
     r"zip\.npy: is an \.npz archive, not an \.npy file"),
    ("npy-named-npz", lambda d: load_files(_npy(d, "arr.npz", LINE)), r"arr\.npz: is an \.npy array, not an \.npz"),
    ("npz-bad-array", lambda d: load_files(_npz(d, "two.npz", good=LINE, bad=np.zeros(5))),
     r"two\.npz\[bad\]: expected an array of shape"),
    ("csv-empty", lambda d: load_files(_text(d, "e.csv", "")), r"e\.csv: \.csv file has no data rows"),
    ("csv-header-only", lambda d: load_files(_text(d, "h.csv", "x,y\n")), r"h\.csv: .* header line but no data rows"),
    ("csv-non-numeric", lambda d: load_files(_text(d, "w.csv", "x,y\n1,2\nthree,4\n")),
     r"w\.csv: non-numeric value 'three' in data row 1 \(header excluded\), column 0"),
    ("csv-empty-field", lambda d: load_files(_text(d, "f.csv", "1,\n3,4\n")),
     r"f\.csv: non-numeric value '' in data row 0"),
    ("csv-wrong-delimiter", lambda d: load_files(_text(d, "semi.csv", "1;2\n3;4\n")),
     r"semi\.csv: \.csv files must be comma separated, the first line uses ';'"),
    ("csv-ragged-rows", lambda d: load_files(_text(d, "r.csv", "1,2\n3,4,5\n")), r"r\.csv: cannot parse \.csv file"),
    ("csv-not-text", lambda d: load_files(_bytes(d, "b.csv", b"\xff\xfe\x00\x01")), r"b\.csv: cannot read \.csv file"),
    ("csv-nan", lambda d: load_files(_text(d, "n.csv", "1,2\nnan,4\n5,6\n")), r"n\.csv: non-finite value .* row 1"),
    ("csv-bad-demo-ids", lambda d: load_files(_text(d, "ids.csv", "demo,x\nnan,1\n0,2\n")),
     r"ids\.csv: column 'demo' has non-finite demo ids"),
    ("csv-demo-with-one-row", lambda d: load_files(_text(d, "m.csv", "demo,x,y\n0,1,2\n0,2,3\n1,5,5\n")),
     r"m\.csv \(demo=1\): needs at least 2 points, got 1"),
    # ------------------------------------------------------------ data specs
    ("unknown-spec-prefix", lambda d: load_spec("mat:Angle"), r"bad dataset spec 'mat:Angle'; valid forms: lasa:NAME"),
    ("spec-without-prefix", lambda d: load_spec("Angle"), r"bad dataset spec 'Angle'"),
    ("unknown-lasa-shape", lambda d: load_spec("lasa:Sshap"), r"unknown LASA shape 'Sshap'\. Did you mean 'Sshape'\?"),
    ("unknown-synthetic-set", lambda d: load_spec("synthetic:two"),
     r"'synthetic:two': unknown synthetic dataset 'two'; valid names: two_goals"),
    ("unknown-synthetic-option", lambda d: load_spec("synthetic:two_goals?speed=3"), r"bad option 'speed=3'"),
    ("non-integer-synthetic-option", lambda d: load_spec("synthetic:two_goals?n_points=many"),
     r"option 'n_points' needs an integer, got 'many'"),
    ("synthetic-one-point", lambda d: load_spec("synthetic:two_goals?n_points=1"),
     r"'synthetic:two_goals\?n_points=1': n_points must be >= 2"),
    ("negative-synthetic-seed", lambda d: load_spec("synthetic:two_goals?seed=-1"), r"seed must be >= 0, got -1"),
    ("files-spec-matches-nothing", lambda d: load_spec(f"files:{d}/*.csv"), r"no \.npy/\.npz/\.csv file matches"),
    ("mix-of-one-spec", lambda d: load_spec("mix:lasa:Angle"), r"a mix needs at least two specs joined by '\+'"),
    ("nested-mix", lambda d: load_spec("mix:lasa:Angle+mix:lasa:Sine"), r"mixes cannot be nested"),
    ("mix-bad-spacing", lambda d: load_spec("mix:lasa:Angle+lasa:Sine#spacing=inf"),
     r"'mix:lasa:Angle\+lasa:Sine#spacing=inf': spacing must be a finite number > 0, got inf"),
    ("mix-unknown-option", lambda d: load_spec("mix:lasa:Angle+lasa:Sine#gap=1"), r"bad option 'gap=1'"),
    lair(("mix-mixed-dimensions", _lair_plus_3d, r"groups have different state dimensions")),
    # ------------------------------------------------------------ real LAIR demos through the pipeline
    lair(("lair-goals-more-than-demos", lambda d: prepare_spec(f"files:{LAIR / 'two'}", preset(
        "tiny", "multi_condor").replace(n_goals=7)), r"files:.*two: cannot find more goals \(n_goals=7\) than "
                                                     r"demonstrations \(6\)")),
    lair(("lair-window-longer-than-demos", lambda d: prepare_spec(f"files:{LAIR / 'e'}", preset("tiny").replace(
        window=2000)), r"files:.*e: demo \d+ has \d+ points, fewer than the training window \(window=2000\)")),
    # ------------------------------------------------------------ config (Config, --set, config.json)
    ("unknown-config-key", lambda d: Config().replace(bogus=1), r"unknown config key\(s\): bogus \(known: method"),
    ("mistyped-config-key", lambda d: Config.from_dict({"lerning_rate": 1e-3}),
     r"unknown config key\(s\): lerning_rate; did you mean 'learning_rate'\?"),
    ("mistyped-set-key", lambda d: parse_overrides(["itrations=5"]),
     r"unknown config key 'itrations' in --set 'itrations=5'; did you mean 'iterations'\?"),
    ("set-without-value", lambda d: parse_overrides(["iterations"]), r"override 'iterations' is not of the form"),
    ("set-wrong-value-type", lambda d: parse_overrides(["iterations=many"]),
     r"--set 'iterations=many': 'many' is not a valid int for 'iterations'"),
    ("set-bad-bool", lambda d: parse_overrides(["saturate=maybe"]), r"'maybe' is not a valid bool for 'saturate'"),
    ("config-wrong-type", lambda d: Config(hidden="big"), r"invalid config: hidden='big' \(must be int, got str\)"),
    ("config-nan", lambda d: Config(learning_rate=float("nan")), r"learning_rate=nan \(must be a finite number\)"),
    ("config-zero-goals", lambda d: Config(n_goals=0), r"invalid config: n_goals=0 \(must be >= 1\)"),
    ("config-goals-single-attractor", lambda d: Config(n_goals=2), r"n_goals=2 \(method 'condor' .*single attractor"),
    ("negative-workspace-margin", lambda d: Config(workspace_margin=-0.1), r"workspace_margin=-0.1 \(must be >= 0\)"),
    ("negative-margin", lambda d: Config(margin=-0.1), r"invalid config: margin=-0.1 \(must be >= 0\)"),
    ("negative-learning-rate", lambda d: Config(learning_rate=-1e-3), r"learning_rate=-0.001 \(must be > 0\)"),
    ("config-window-below-2", lambda d: Config(window=1), r"window=1 \(must be >= 2\)"),
    ("resample-shorter-than-window", lambda d: Config(resample=5),
     r"resample=5 \(the resampled demos would be shorter than window=15\)"),
    ("max-points-shorter-than-window", lambda d: Config(max_points=5),
     r"max_points=5 \(the subsampled demos could be shorter than window=15\)"),
    ("max-points-below-2", lambda d: prepare([LINE], max_points=1), r"demos: max_points must be an integer >= 2"),
    ("unknown-space", lambda d: Config(method="multi_puma", n_goals=2, space="R3xQ4"), r"space='R3xQ4' \(unknown part"),
    ("space-without-puma", lambda d: Config(space="R3xS3"), r"space='R3xS3' with method 'condor'"),
    ("space-dimension-mismatch", lambda d: prepare([LINE], space="R3xS3"), r"space 'R3xS3' has 7 coordinates"),
    ("zero-quaternion", lambda d: prepare([_zero_quaternion()], space="R3xS3"),
     r"demos: demo 0: point 4 has a sphere part \(coordinates 3-6\) of norm 0"),
    ("unknown-pose-set", lambda d: load_spec("poses:three_poses"), r"unknown pose set 'three_poses'"),
    ("bad-pose-option", lambda d: load_spec("poses:two_poses?goals=3"), r"bad option 'goals=3'"),
    ("unknown-method", lambda d: Config(method="condr"), r"method='condr' \(valid: condor"),
    ("unknown-preset", lambda d: preset("huge"), r"unknown preset 'huge' \(valid: condor"),
    ("grid-too-large-for-dimension", lambda d: _evaluate_grid(100, dim=6), r"grid=100 in 6-D is 1000000000000 starts"),
    ("grid-below-2", lambda d: _evaluate_grid(1, dim=2), r"grid=1 in 2-D .*need >= 2 per axis"),
    ("evaluate-run-without-data", lambda d: run_spec(d / "run", {}), r"run .*run: config.json names no data; "
     r"pass --data SPEC"),
    ("plot-run-without-data", lambda d: run_spec(d / "run", {}, data_option=False),
     r"run .*run: config.json names no data; use mamp evaluate --data SPEC"),
    ("evaluate-table1-cell", lambda d: run_spec(d / "cell", {"specs": ["lasa:Sshape", "lasa:Leaf_1"],
                                                             "datasets": ["Sshape", "Leaf_1"]}),
     r"cell: a Table 1 cell \(runs over Sshape, Leaf_1, dataset-major\) names no single data spec; "
     r"pass --dataset NAME to take one dataset's runs, or pass --data SPEC"),
    ("evaluate-unknown-cell-dataset", lambda d: select_cell_dataset(d / "cell", {"specs": ["lasa:Sshape"],
                                                                                "datasets": ["Sshape"]}, "Leaf_1"),
     r"--dataset Leaf_1: run .*cell holds no such dataset \(valid: Sshape, or an index 0..0\)"),
    ("evaluate-dataset-of-plain-run", lambda d: select_cell_dataset(d / "run", {"data": "lasa:Sshape"}, "Sshape"),
     r"--dataset Sshape: run .*run is not a Table 1 cell"),
    # ------------------------------------------------------------ contours (image:, shape:, point arrays)
    ("missing-image", lambda d: contour_from_image(str(d / "nope.png")), r"nope\.png: no such image file"),
    ("not-an-image-file", lambda d: contour_from_image(_text(d, "notes.txt", "a circle\n")),
     r"notes\.txt: not an image file \(OpenCV recognises no image format in it\)"),
    ("unreadable-image", lambda d: contour_from_image(_png(d, "cut.png", _with_square(_canvas(), 40, 40, 0), 60)),
     r"cut\.png: unreadable image: OpenCV recognises the format but cannot decode the file \(corrupt or truncated"),
    ("blank-image", lambda d: contour_from_image(_png(d, "white.png", _canvas())),
     r"white\.png: blank image \(every pixel is 255\): no foreground shape"),
    ("full-image", lambda d: contour_from_image(_png(d, "inverted.png", _with_square(_canvas(0), 40, 40, 255))),
     r"inverted\.png: the foreground fills the image \(the shape touches all four borders\)"),
    ("tiny-contour", lambda d: contour_from_image(_png(d, "dot.png", _with_square(_canvas(), 50, 5, 0))),
     r"dot\.png: tiny contour: the largest shape has 16 contour points and an area of 16 px\^2 \(need >= 20 "
     r"points and >= 100 px\^2\)"),
    ("too-thin-shape", lambda d: contour_from_image(_png(d, "bar.png", _with_square(_canvas(), 20, 80, 0)[:, :30])),
     r"bar\.png: the shape is too thin for the 13x13 erosion kernel"),
    ("image-wrong-dtype", lambda d: contour_from_image(np.ones((50, 50))), r"image: expected a uint8 image"),
    ("open-contour", lambda d: contour_from_points(ARC, ordered=True, name="arc"),
     r"arc: the contour is not closed: the step from point 199 to point 0 \(in the given order\) is 17\.4, 83x "
     r"the median spacing"),
    ("unknown-contour-spec", lambda d: load_contour_spec("img:cat.png"),
     r"bad contour spec 'img:cat\.png'; valid forms: image:PATH"),
    ("unknown-builtin-image", lambda d: load_contour_spec("image:builtin/hart"),
     r"'image:builtin/hart': unknown built-in image 'hart'\. Did you mean 'heart'\? Valid names: circle, star"),
    ("unknown-analytic-shape", lambda d: load_contour_spec("shape:hexagon"),
     r"'shape:hexagon': unknown analytic shape 'hexagon'\. Valid shapes: circle, ellipse, triangle, star, heart"),
]


def _evaluate_grid(grid, dim):
    from mamp_jax.evaluate import evaluate
    from mamp_jax.methods import build_model

    return evaluate(build_model(preset("tiny"), dim), None, None, None, grid=grid, grid_steps=1, threshold=1.0)


def _case_id(case):
    return case.id if hasattr(case, "id") else case[0]


@pytest.mark.parametrize(("name", "trigger", "message"), CASES, ids=[_case_id(c) for c in CASES])
def test_bad_input_raises_a_value_error_naming_input_and_problem(name, trigger, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        trigger(tmp_path)


def _names(cases) -> list[str]:
    return [c.values[0] if hasattr(c, "values") else c[0] for c in cases]


def test_case_names_are_unique_and_regexes_compile():
    names = _names(CASES) + _names(CLI_CASES)
    assert len(names) == len(set(names))
    for case in CASES + CLI_CASES:
        re.compile(case.values[2] if hasattr(case, "values") else case[2])


def _troubleshooting_section() -> str:
    page = (ROOT / "docs" / "troubleshooting.md").read_text()
    match = re.search(r"^## Bad input\n(.*?)(?=^## |\Z)", page, re.S | re.M)
    assert match, "docs/troubleshooting.md has no '## Bad input' section"
    return match.group(1)


def test_readme_troubleshooting_table_lists_every_case():
    section = _troubleshooting_section()
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    listed = {re.match(r"\| `([^`]+)`", row).group(1) for row in rows}
    names = set(_names(CASES)) | set(_names(CLI_CASES))
    assert not names - listed, f"cases missing from docs/troubleshooting.md's table: {sorted(names - listed)}"
    stale = listed - names
    assert not stale, f"docs/troubleshooting.md rows with no test case: {sorted(stale)}"

# ---------------------------------------------------------------- the command line: exit code 2, stderr


CLI_CASES = [
    ("cli-missing-data-files", ["--data", "files:/nonexistent"], r"/nonexistent: no such file or folder"),
    ("cli-goals-more-than-demos", ["--data", "synthetic:two_goals?n_points=60", "--goals", "9"],
     r"cannot find more goals \(n_goals=9\) than demonstrations \(8\)"),
    ("cli-zero-goals", ["--goals", "0"], r"invalid config: n_goals=0 \(must be >= 1\)"),
    ("cli-mistyped-set-key", ["--set", "lerning_rate=1e-3"], r"did you mean 'learning_rate'\?"),
    ("cli-window-longer-than-demos", ["--data", "synthetic:two_goals?n_points=60", "--set", "window=100"],
     r"demo 0 has 60 points, fewer than the training window \(window=100\)"),
    ("cli-negative-workspace-margin", ["--set", "workspace_margin=-1"], r"workspace_margin=-1.0 \(must be >= 0\)"),
    ("cli-unknown-lasa-shape", ["--data", "lasa:Sshap"], r"Did you mean 'Sshape'\?"),
    ("cli-zero-seeds", ["--seeds", "0"], r"--seeds 0: must be >= 1"),
    lair(("cli-lair-goals-more-than-demos", ["--data", f"files:{LAIR / 'two'}", "--goals", "7"],
          r"than demonstrations \(6\)")),
]


@pytest.mark.parametrize(("name", "argv", "message"), CLI_CASES, ids=[_case_id(c) for c in CLI_CASES])
def test_cli_bad_input_exits_2_and_writes_nothing(name, argv, message, tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["train", "--preset", "tiny", "--no-progress", "--out", str(out), *argv])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert re.search(r"^mamp train: error: .*" + message, captured.err, re.M), captured.err
    assert captured.out == ""
    assert not out.exists(), "a failing 'mamp train' must not leave a half-written run folder"
    assert list(tmp_path.iterdir()) == []


def test_cli_argument_type_error_is_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["train", "--goals", "two"])
    assert info.value.code == 2
    assert "--goals: invalid int value: 'two'" in capsys.readouterr().err
