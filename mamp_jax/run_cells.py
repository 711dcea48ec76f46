"""The runs a command works on: a run folder's data spec, or one dataset's block of runs in a Table 1 cell
(folders written by ``experiments/table1.py --save-params``)."""

from __future__ import annotations

import re
from typing import NamedTuple

import jax
import numpy as np


def run_spec(run_dir, meta: dict, data_option: bool = True) -> str:
    """The data spec a run was trained on, from its config.json; a clear error where it names none
    (``data_option``: whether the command takes ``--data`` instead)."""
    if meta.get("data"):
        return meta["data"]
    fix = "pass --data SPEC to evaluate every run on that data" if data_option else "use mamp evaluate --data SPEC"
    if meta.get("specs"):  # a Table 1 cell kept with table1.py --save-params: one block of runs per dataset
        datasets = ", ".join(meta.get("datasets", meta["specs"]))
        raise ValueError(f"run {run_dir}: a Table 1 cell (runs over {datasets}, dataset-major) names no single "
                         f"data spec; pass --dataset NAME to take one dataset's runs, or {fix}; for a "
                         f"stacked_condor cell, experiments/stacked_traps.py CELL --run R explains its traps")
    raise ValueError(f"run {run_dir}: config.json names no data; {fix}")


def safe_name(name: str) -> str:
    """``name`` as one folder name."""
    return re.sub(r"[^\w.+=-]", "_", name)


class CellSelection(NamedTuple):
    """One dataset's block of runs in a Table 1 cell: runs ``start .. stop - 1`` of its params."""

    name: str
    index: int  # in the cell's datasets
    start: int
    stop: int
    spec: str | None  # None where the cell's spec names a folder it does not record


def select_cell_dataset(run_dir, meta: dict, dataset: str) -> CellSelection:
    """The runs of ``dataset`` (a name from the cell's ``datasets``, or its index) in a Table 1 cell written by
    ``table1.py --save-params`` (runs dataset-major: run r belongs to dataset r // seeds)."""
    specs = meta.get("specs")
    if not specs:
        raise ValueError(f"--dataset {dataset}: run {run_dir} is not a Table 1 cell (its config.json lists no "
                         f"datasets); --dataset applies to folders written by table1.py --save-params")
    names = list(meta.get("datasets", specs))
    if dataset in names:
        index = names.index(dataset)
    elif dataset.lstrip("-").isdigit() and 0 <= int(dataset) < len(names):
        index = int(dataset)
    else:
        raise ValueError(f"--dataset {dataset}: run {run_dir} holds no such dataset (valid: "
                         f"{', '.join(names)}, or an index 0..{len(names) - 1})")
    seeds = int(meta.get("seeds", 1))
    spec = meta.get("resolved_specs", specs)[index]
    return CellSelection(names[index], index, index * seeds, (index + 1) * seeds, None if "{" in spec else spec)


def cell_runs(run_dir, params, meta: dict, dataset: str | None, spec: str | None, data_option: bool = True):
    """``(params, spec, selection)``: the params and data spec a command works on, one dataset's block of a
    Table 1 cell when ``dataset`` is given (or when the cell holds one dataset and no ``spec`` is given)."""
    chosen = dataset
    if dataset is None and spec is None and len(meta.get("specs") or ()) == 1:
        dataset = "0"  # a one-dataset cell: its runs, on its data
    if dataset is None:
        return params, spec, None
    sel = select_cell_dataset(run_dir, meta, dataset)
    n_runs = int(np.shape(params.stats.x_min)[0])
    if sel.stop > n_runs:
        raise ValueError(f"--dataset {dataset}: run {run_dir} holds {n_runs} runs, fewer than its datasets x seeds "
                         f"({len(meta['specs'])} x {meta.get('seeds', 1)})")
    if spec is None and sel.spec is None:
        what = f"--dataset {chosen}" if chosen is not None else f"run {run_dir}"
        raise ValueError(f"{what}: the cell's spec {meta['specs'][sel.index]!r} names a folder the cell does not "
                         f"record (saved before table1.py kept resolved specs); "
                         + ("pass --data SPEC with that folder" if data_option else
                            "use mamp evaluate --dataset NAME --data SPEC with that folder"))
    params = jax.tree.map(lambda a: a[sel.start:sel.stop], params)
    return params, spec or sel.spec, sel


__all__ = ["CellSelection", "cell_runs", "run_spec", "safe_name", "select_cell_dataset"]
