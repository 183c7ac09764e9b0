"""Sharded batches over 4 host devices agree with one device (bit for bit), padding included; so do an
identification's swarms split over them."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from axial_jax.engines import sharding
from axial_jax.errors import InputError

pytestmark = pytest.mark.slow  # end to end: CI runs it; the README's quick command leaves it out


def test_sharded_rollouts_and_identification_match_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    script = Path(__file__).with_name("sharded_check.py")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["devices"] == 4
    assert report["shapes"][0] == [7] and report["shapes"][1][0] == 7
    assert report["fitness_bitwise"] and report["traces_bitwise"]
    assert report["k_max_abs_diff"] == 0.0 and report["c_max_abs_diff"] == 0.0
    assert report["parts_bitwise"], report["parts_iterations"]


def test_device_choice_is_checked():
    assert sharding.mesh(1).devices.size == 1
    with pytest.raises(InputError, match="devices must be in"):
        sharding.mesh(0)
    with pytest.raises(InputError, match="devices must be in"):
        sharding.mesh(10_000)
