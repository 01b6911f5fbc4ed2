"""Which Taichi backend the command line and the benchmarks run on (ti.init with fallbacks).

The default, `auto`, fits the machine: CUDA when a CUDA device works, Vulkan when it runs on a
hardware GPU, else the CPU. Software Vulkan (Mesa's lavapipe/llvmpipe, SwiftShader) counts as
no GPU: it is slower than the CPU backend. The environment variable DESTRUCTION_ARCH sets
another default (the tests set cpu); `--arch` always wins.
"""
import json
import os
import subprocess
import sys

ARCHS = ("auto", "cpu", "vulkan", "cuda", "gpu")
ARCH_ENV = "DESTRUCTION_ARCH"

COMPILE_OPTIONS = dict(offline_cache=True, offline_cache_max_size_of_files=2 ** 30, cfg_optimization=False)
"""How every process compiles its kernels. Kernels go to Taichi's offline cache, which may
hold 1 GiB: at Taichi's default of 100 MB, a process that leaves it fuller deletes a quarter
of it, and the six scenes with their renderers and the test suite's worlds fill about that
much, so they would keep compiling each other's kernels again. Its control-flow-graph
optimisation pass is skipped: a cold 3-frame render of the wall takes 37 s instead of 62 s,
and substeps and drawing run no slower (interleaved bench sim and bench realtime runs agree
within 1-4%)."""
CPU_COMPILE_OPTIONS = dict(advanced_optimization=False, fast_math=False)
"""On the CPU, Taichi's own IR optimisations are skipped too (LLVM optimises the same loops
again): a cold 3-frame render of the wall takes 29 s instead of 40 s, and wall frames simulate
and draw as fast (4 interleaved pairs of 12 frames at 320x180: sim median 880 ms [818, 975]
against 906 [796, 960], raster 31.2 ms against 30.7). Fast math is off, so that a float
expression rounds the same wherever LLVM places it: one thread then runs the solver's loops
serially with the bits of two threads' parallel loops (ti_sim/dispatch.py). The wall at
640x360 simulates and draws as fast without it (two interleaved pairs of 12-frame renders:
sim 625 and 674 ms per frame against 655 and 780, raster 43.0 and 42.9 ms against 41.5 and
47.9; bench sim at 16k elements, 9.96 and 9.89 ms a substep against 10.57 and 9.87)."""


def lighten_kernel_frontend():
    """Make Taichi's Python front end (run for every kernel in every process, even when the
    offline cache holds the compiled kernel, since the cache key is the front end's output)
    stop redoing work whose result it throws away:
    - for every AST node it formats a caret diagram of the source for error messages (70k
      nodes in one `drop` render, through textwrap); a node's position becomes its file,
      line, function and source line, which errors and warnings still name;
    - it reads, detabs and dedents a function's source again at every call site of the
      function; that source is read once per function.
    A warm one-frame `render --scene drop` takes 8.3 s instead of 13.3 (2 pairs, this 2-core
    CPU); the compiled kernels are the same (the offline cache hits as before)."""
    import functools
    import textwrap
    import types
    from taichi.lang import kernel_impl
    from taichi.lang.ast import ast_transformer_utils
    context = ast_transformer_utils.ASTTransformerContext
    if getattr(context, "lightened", False):
        return

    def position(self, node):
        return (f'File "{self.file}", line {node.lineno + self.lineno_offset}, in '
                f'{self.func.func.__name__}:\n{self.src[node.lineno - 1].strip()}\n')

    context.get_pos_info, context.lightened = position, True
    once = functools.lru_cache(maxsize=None)
    kernel_impl.getsourcelines = once(kernel_impl.getsourcelines)
    kernel_impl.getsourcefile = once(kernel_impl.getsourcefile)
    kernel_impl.textwrap = types.SimpleNamespace(fill=once(textwrap.fill), dedent=once(textwrap.dedent))


class BackendError(Exception):
    """The requested backend is absent; the message is one sentence."""


def default_arch() -> str:
    """The backend used when --arch is not given: $DESTRUCTION_ARCH, else auto."""
    return os.environ.get(ARCH_ENV) or "auto"


def probe_gpus() -> dict:
    """{"cuda": [names], "vulkan": [(name, kind)]} from app.gpu_probe, run in a subprocess;
    empty when the probe fails."""
    try:
        done = subprocess.run([sys.executable, "-m", "app.gpu_probe"], capture_output=True, text=True,
                              timeout=60, cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        found = json.loads(done.stdout) if done.returncode == 0 else {}
    except (OSError, ValueError, subprocess.TimeoutExpired):
        found = {}
    return {"cuda": list(found.get("cuda", [])), "vulkan": [tuple(d) for d in found.get("vulkan", [])]}


def gpu_plan(gpus: dict) -> tuple[list[str], str]:
    """The backends to try in order on a machine with these GPUs, and why, in a few words."""
    hardware = [name.split(" (")[0] for name, kind in gpus["vulkan"] if kind != "cpu"]
    software = [name.split(" (")[0] for name, kind in gpus["vulkan"] if kind == "cpu"]
    if gpus["cuda"]:
        return ["cuda", "vulkan", "cpu"] if hardware else ["cuda", "cpu"], f"CUDA device {gpus['cuda'][0]}"
    if hardware:
        return ["vulkan", "cpu"], f"Vulkan on the GPU {hardware[0]}, no CUDA device"
    if software:
        return ["cpu"], f"no CUDA device, and Vulkan only through the software renderer {software[0]}"
    return ["cpu"], "no CUDA or Vulkan device"


def resolve_arch(arch: str) -> str:
    """The backend `auto` and `gpu` stand for on this machine (the first of gpu_plan), others
    as they are: what a benchmark hands its workers, which may run an older revision."""
    return gpu_plan(probe_gpus())[0][0] if arch in ("auto", "gpu") else arch


chosen = ""
"""Which backend the last init_taichi started and why, as one line ("backend: cpu (...)");
the command line prints it once the scene is built, so that bad input stays one sentence."""


def init_taichi(arch: str = "cpu", seed: int = 0, keep_running: bool = False, **extra) -> str:
    """ti.init on `arch` with random seed `seed`; returns the backend's name (cpu, vulkan,
    cuda). arch: cpu, vulkan or cuda (that one, or BackendError), auto or gpu (the machine's
    GPU as `gpu_plan` orders them, else the CPU). Sets `chosen`. keep_running: when
    Taichi is already initialised, keep it as it is (and name its backend: cpu for any CPU).
    `extra` goes to ti.init as it is (e.g. offline_cache_file_path)."""
    global chosen
    import taichi as ti
    from taichi.lang import impl
    if keep_running and impl.get_runtime().prog is not None:
        name = running_arch()
        return name if name in ARCHS else "cpu"
    if arch not in ARCHS:
        raise BackendError(f"unknown backend {arch!r}; use one of {', '.join(ARCHS)}.")
    lighten_kernel_frontend()
    options = dict(COMPILE_OPTIONS, random_seed=seed, **extra)
    if "TI_LOG_LEVEL" not in os.environ and "log_level" not in options:  # else the environment sets it
        options["log_level"] = ti.ERROR
    if arch in ("auto", "gpu"):
        candidates, reason = gpu_plan(probe_gpus())
    else:
        candidates, reason = [arch], f"{arch} as asked"
    for name in candidates:
        if name == "cpu":
            if arch == "gpu":
                reason = f"no GPU backend here: {reason}"
            ti.init(arch=ti.cpu, **dict(CPU_COMPILE_OPTIONS, **options))
            break
        try:
            ti.init(arch=getattr(ti, name), enable_fallback=False, **options)
            break
        except Exception:  # taichi raises RuntimeError or its own types when a backend is absent
            if len(candidates) == 1:
                raise BackendError(f"the {arch} backend is not available on this machine; use --arch "
                                   "cpu, or leave --arch out to take the best backend present.") from None
            reason = f"{name} failed to start"
    chosen = f"backend: {name} ({reason})"
    return name


def running_arch() -> str:
    """The backend Taichi runs on, as Taichi names it (x64, arm64, cuda, vulkan, ...)."""
    from taichi.lang import impl
    return str(impl.current_cfg().arch).split(".")[-1]
