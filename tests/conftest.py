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
os.environ.setdefault("TI_CPU_MAX_NUM_THREADS", "1")
"""One Taichi thread per test process, the command lines the tests start included: pytest runs
one worker per core, and a second thread in each would only contend for the cores (the results
do not depend on it: test_determinism runs 1 and 2 threads against each other)."""

SLOW_MODULES_FIRST = ("test_stress.py", "test_crushing.py", "test_determinism.py", "test_control.py",
                      "test_cli.py", "test_export.py")
"""Modules holding the longest tests and fixtures (a minute or more each, cold), run first so
that neither worker is left finishing one of them alone at the end (pytest-xdist hands each
worker half of the list in order and lets an idle one take from the other's end)."""


def pytest_collection_modifyitems(items):
    def rank(item):
        module = os.path.basename(item.nodeid.split("::")[0])
        return SLOW_MODULES_FIRST.index(module) if module in SLOW_MODULES_FIRST else len(SLOW_MODULES_FIRST)
    items.sort(key=rank)  # stable: the order within a module is kept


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
