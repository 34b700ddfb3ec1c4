"""warpose.device (Warp's configuration, device names, the kernel cache and the first-run
compile) and warpose.extras (a missing optional extra is one error naming its pip command)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

from warpose import device as wdev
from warpose import extras
from warpose import kernel_cache as kc
from warpose.errors import DeviceError, WarposeError

ROOT = Path(__file__).resolve().parents[1]


def test_resolve_device_names_and_refusals():
    assert str(wdev.resolve_device("cpu")) == "cpu"
    assert wdev.resolve_device(None) is not None
    for bad in ("gpu", "cpu:0", "tpu"):
        with pytest.raises(DeviceError, match="unknown device"):
            wdev.resolve_device(bad)
    import warp as wp

    if not wp.is_cuda_available():
        with pytest.raises(DeviceError, match="no CUDA device is available here"):
            wdev.resolve_device("cuda:0")


def test_configure_warp_makes_warp_quiet_and_pins_the_cache():
    import warp as wp

    wdev.init_warp()
    assert wp.config.log_level >= wp.LOG_WARNING  # no banner, no "Module ... load" lines
    cache = wdev.kernel_cache_dir()
    assert cache.is_dir() and cache.name == wp.config.version  # Warp's per-version sub-folder


def test_modules_to_compile_reads_the_kernel_cache(tmp_path):
    """Every launched module counts as missing against an empty cache folder and as present
    once compiled there (the file names Warp's module hashes give)."""
    import warp as wp

    dev = wdev.resolve_device("cpu")
    kc.compile_kernels(dev, log=lambda msg: None)  # whatever the real cache lacked is there now
    assert kc.modules_to_compile(dev) == []
    saved = wp.config.kernel_cache_dir
    try:
        wp.config.kernel_cache_dir = str(tmp_path)
        names = [m.name for m in kc._kernel_modules(dev)]
        assert {"warpose.kernels.fitness", "warpose.kernels.operators", "warpose.kernels.kinematics",
                "warpose.kernels.raycast", "warpose.search.step"} <= set(names)
        assert any(n.startswith("hill_climb") for n in names)  # the hill-climb made for the humanoid
        assert not any(kc._is_cached(m, dev) for m in kc._kernel_modules(dev))
    finally:
        wp.config.kernel_cache_dir = saved
    assert all(kc._is_cached(m, dev) for m in kc._kernel_modules(dev))


def test_a_cold_cache_announces_the_compile_once_and_a_warm_one_says_nothing(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "WARP_CACHE_PATH": str(tmp_path / "cache")}
    code = ("from warpose.kernel_cache import compile_kernels; import sys; "
            "s = compile_kernels('cpu'); print('compiled' if s else 'cached')")
    first = scaled_run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900)
    assert first.returncode == 0, first.stderr[-3000:]
    assert first.stdout.strip() == "compiled"
    err = first.stderr.strip().splitlines()
    assert err[0] == "warpose: compiling kernels (first run only, 10 to 40 s on a CPU)", err  # before the wait
    assert "kernel module(s) for cpu in" in err[-1] and str(tmp_path / "cache") in err[-1], err
    assert not any("CUDA driver" in line for line in err)
    second = scaled_run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0 and second.stdout.strip() == "cached" and second.stderr == "", second.stderr


def test_require_names_the_extra_and_its_pip_command():
    extras.EXTRAS["_probe"] = ("warpose", "surely_not_a_module_xyz")
    try:
        with pytest.raises(extras.MissingExtraError) as e:
            extras.require("_probe", "--probe")
        assert str(e.value) == ("--probe needs the _probe extra (surely_not_a_module_xyz not installed): "
                                "pip install 'warpose[_probe]'")
        assert isinstance(e.value, WarposeError) and isinstance(e.value, ImportError)
        extras.require("_probe", modules=("warpose",))  # only what the feature needs
        assert extras.available("_probe", ("warpose",)) and not extras.available("_probe")
    finally:
        del extras.EXTRAS["_probe"]
    with pytest.raises(ValueError, match="unknown extra"):
        extras.require("nonsense")
    assert set(extras.EXTRAS) == {"ray", "models", "test", "video"}
