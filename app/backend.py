"""Which Taichi backend the command line and the benchmarks run on (ti.init with fallbacks)."""
import os
import sys

ARCHS = ("cpu", "vulkan", "cuda", "gpu")

COMPILE_OPTIONS = dict(offline_cache=True, cfg_optimization=False)
"""How every process compiles its kernels. Kernels go to Taichi's offline cache, and its
control-flow-graph optimisation pass is skipped: a cold 3-frame render of the wall takes 37 s
instead of 62 s, and substeps and drawing run no slower (interleaved bench sim and bench
realtime runs agree within 1-4%)."""


class BackendError(Exception):
    """The requested backend is absent; the message is one sentence."""


def init_taichi(arch: str = "cpu", seed: int = 0, keep_running: bool = False, **extra) -> str:
    """ti.init on `arch` (cpu, vulkan, cuda, or gpu: CUDA, then Vulkan, then the CPU with a
    note on stderr) with random seed `seed`; returns the backend's name (cpu, vulkan, cuda).
    An absent or unknown backend raises BackendError. keep_running: when Taichi is already
    initialised, keep it as it is (and name its backend: cpu for any CPU). `extra` goes to
    ti.init as it is (e.g. offline_cache_file_path)."""
    import taichi as ti
    from taichi.lang import impl
    if keep_running and impl.get_runtime().prog is not None:
        name = running_arch()
        return name if name in ARCHS else "cpu"
    options = dict(COMPILE_OPTIONS, random_seed=seed, **extra)
    if "TI_LOG_LEVEL" not in os.environ and "log_level" not in options:  # else the environment sets it
        options["log_level"] = ti.ERROR
    candidates = {"cpu": ["cpu"], "vulkan": ["vulkan"], "cuda": ["cuda"], "gpu": ["cuda", "vulkan"]}
    if arch not in candidates:
        raise BackendError(f"unknown backend {arch!r}; use one of {', '.join(ARCHS)}.")
    for name in candidates[arch]:
        if name == "cpu":
            ti.init(arch=ti.cpu, **options)
            return "cpu"
        try:
            ti.init(arch=getattr(ti, name), enable_fallback=False, **options)
            return name
        except Exception:  # taichi raises RuntimeError or its own types when a backend is absent
            continue
    if arch == "gpu":
        print("no GPU backend (CUDA or Vulkan) is available here: running on the CPU.",
              file=sys.stderr, flush=True)
        ti.init(arch=ti.cpu, **options)
        return "cpu"
    raise BackendError(f"the {arch} backend is not available on this machine; use --arch cpu, "
                       "or --arch gpu to take the best backend present.")


def running_arch() -> str:
    """The backend Taichi runs on, as Taichi names it (x64, arm64, cuda, vulkan, ...)."""
    from taichi.lang import impl
    return str(impl.current_cfg().arch).split(".")[-1]
