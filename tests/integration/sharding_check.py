"""Sharded training on simulated CPU devices, in its own process (the device count is fixed when JAX starts):
``JAX_NUM_CPU_DEVICES=4 python tests/integration/sharding_check.py``. Prints one JSON object;
tests/integration/test_sharding.py asserts."""

import json
from pathlib import Path

import jax
import numpy as np

from mamp_jax.config import preset
from mamp_jax.prepared import prepare_spec
from mamp_jax.training import fit, seed_keys

out = {"devices": len(jax.devices())}
config = preset("tiny", "multi_condor").replace(iterations=40, chunk=20, select_every=0)
data = prepare_spec("synthetic:two_goals", config).dataset
keys = seed_keys(0, 6)  # 6 runs over 4 devices: padded to 8
plain = fit(config, data, keys, progress=False)
sharded = fit(config, data, keys, progress=False, devices="all")
leaves = jax.tree.leaves(sharded.params.net)
out["sharded_devices"] = len(leaves[0].sharding.device_set)
out["shape"] = list(leaves[0].shape)
out["max_difference"] = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                            for a, b in zip(jax.tree.leaves(plain.params.net), leaves))
out["loss_difference"] = max(float(np.max(np.abs(plain.logs[k] - sharded.logs[k]))) for k in plain.logs)
out["logs_shape"] = list(next(iter(sharded.logs.values())).shape)
# float16 layers: the loss scale's state is sharded with the runs, and the skipped steps come back per run
half = config.replace(activation_dtype="float16", loss_scale=2.0**40)
half_plain = fit(half, data, keys, progress=False)
half_sharded = fit(half, data, keys, progress=False, devices="all")
out["half_max_difference"] = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                                 for a, b in zip(jax.tree.leaves(half_plain.params.net),
                                                 jax.tree.leaves(half_sharded.params.net)))
out["half_skipped"] = [half_plain.skipped_steps.tolist(), half_sharded.skipped_steps.tolist()]
# datasets batched over runs (data_axis=0), as table1.py trains them
stacked = jax.tree.map(lambda a: np.stack([a] * 4), data)
per_data = fit(config, stacked, seed_keys(0, 4), data_axis=0, progress=False, devices=2)
out["data_axis_devices"] = len(jax.tree.leaves(per_data.params.net)[0].sharding.device_set)
try:
    fit(config, data, keys, progress=False, devices=9)
    out["too_many"] = "accepted"
except ValueError as e:
    out["too_many"] = str(e)
# the command line: 4 seeds over all 4 devices, and a seed count the devices do not divide
import tempfile  # noqa: E402

from mamp_jax.cli import main  # noqa: E402

with tempfile.TemporaryDirectory() as tmp:
    out["cli_rc"] = main(["train", "--method", "multi_condor", "--preset", "tiny", "--iterations", "20", "--seeds",
                          "4", "--devices", "all", "--no-progress", "--out", f"{tmp}/run"])
    out["cli_params"] = (Path(tmp) / "run" / "params.msgpack").is_file()
    out["cli_rc_bad"] = main(["train", "--method", "multi_condor", "--preset", "tiny", "--iterations", "20",
                              "--seeds", "3", "--devices", "4", "--no-progress", "--out", f"{tmp}/bad"])
    out["cli_bad_left"] = (Path(tmp) / "bad").exists()
try:  # run groups split the runs on one device: with a mesh too, the run is refused
    fit(config.replace(run_groups=2), data, keys, progress=False, devices="all")
    out["groups_refused"] = ""
except ValueError as error:
    out["groups_refused"] = str(error)
print("SHARDING_CHECK " + json.dumps(out))
