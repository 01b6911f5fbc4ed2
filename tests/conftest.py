"""Shared fixtures: one Taichi runtime per test on the requested backend.

Tests run on the CPU backend, the command lines they start included (DESTRUCTION_ARCH=cpu,
whatever GPU the machine has); those that take the `arch` fixture also run on Vulkan when
Mesa's lavapipe (or a real Vulkan driver) is present.
"""
import functools
import os
import subprocess
import sys

import pytest
import taichi as ti

from app.backend import ARCH_ENV, init_taichi

os.environ[ARCH_ENV] = "cpu"


@functools.lru_cache(maxsize=None)
def vulkan_available() -> bool:
    """Probe Vulkan in a subprocess so a failing driver cannot poison this process."""
    probe = "import taichi as ti; ti.init(arch=ti.vulkan, enable_fallback=False)"
    try:
        done = subprocess.run([sys.executable, "-c", probe], capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def _archs():
    return ["cpu", pytest.param("vulkan", marks=pytest.mark.vulkan)]


@pytest.fixture(params=_archs())
def arch(request):
    """Initialise Taichi on one backend for this test and reset it afterwards."""
    name = request.param
    if name == "vulkan" and not vulkan_available():
        pytest.skip("no Vulkan driver on this machine")
    init_taichi(name, log_level=ti.WARN)
    yield name
    ti.reset()


@pytest.fixture
def cpu():
    """Taichi on the CPU backend only (bit-exactness, float-heavy reference tests)."""
    init_taichi("cpu", log_level=ti.WARN)
    yield "cpu"
    ti.reset()
