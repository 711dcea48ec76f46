"""The device line every record carries: on CPU it names the CPU model, since results differ across models."""

import os

import jax
import pytest

from mamp_jax.device import cpu_model, device_description


def test_cpu_model_reads_the_model_name_line(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: Vendor\nmodel name\t: Example CPU 9000 @ 3.00GHz\nflags\t: fpu\n")
    assert cpu_model(info) == "Example CPU 9000 @ 3.00GHz"


def test_cpu_model_without_cpuinfo_falls_back_to_a_nonempty_name(tmp_path):
    name = cpu_model(tmp_path / "missing")
    assert isinstance(name, str) and name


@pytest.mark.skipif(jax.devices()[0].platform != "cpu", reason="the CPU form of the device line")
def test_cpu_device_description_names_model_and_cores():
    text = device_description()
    assert text.startswith(f"cpu:{cpu_model()} ({os.cpu_count()} cores) x")
