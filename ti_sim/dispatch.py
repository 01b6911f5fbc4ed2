"""How the solver's loops are dispatched on the running backend.

On the CPU every parallel loop hands its work to Taichi's thread pool and waits for it: 16-22
us a loop on a 2-core machine however little it does, on one thread as on two, against about
1.6 us for the same 300-iteration loop run serially. On one thread the pool buys nothing, so
there the solver's loops all run serially, in the order the pool's one worker would run them.
That gives the same bits as the parallel loops only without LLVM's fast math: with it, the
same expression is rounded differently (fused multiply-adds, reassociation) inside a serial
loop than as a parallel loop's body, so serial loops are taken only where fast math is off
(app.backend turns it off on the CPU; test_determinism runs one thread against two).
"""
import taichi as ti


def on_cpu() -> bool:
    return ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64)


def serial_loops() -> bool:
    """Whether the solver's parallel loops should run serially: on a CPU with one thread and
    without fast math."""
    cfg = ti.lang.impl.current_cfg()
    return on_cpu() and cfg.cpu_max_num_threads == 1 and not cfg.fast_math
