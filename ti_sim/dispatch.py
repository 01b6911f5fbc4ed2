"""How the solver's loops are dispatched on the running backend.

On the CPU every parallel loop hands its work to Taichi's thread pool and waits for it: 16-22
us a loop on a 2-core machine however little it does, on one thread as on two, against about
1.6 us for the same 300-iteration loop run serially. On one thread the pool buys nothing, so
there the solver's loops all run serially, in the order the pool's one worker would run them.
That gives the same bits as the parallel loops only without LLVM's fast math: with it, the
same expression is rounded differently (fused multiply-adds, reassociation) inside a serial
loop than as a parallel loop's body, so serial loops are taken only where fast math is off
(app.backend turns it off on the CPU; test_determinism runs one thread against two).

A small world's loops are too short to pay for the pool on two threads either: below
SERIAL_BELOW_ELEMENTS elements the solver runs serially whatever the thread count, with the
same bits. The choice is the whole world's, not each loop's: with the bond and force loops
parallel and the rest serial, a substep measured slower than either way alone (the pool's
workers go idle during the serial tasks and must wake). Only the debris pool's loop, whose
length is the pool's, keeps the thread rule.
"""
import taichi as ti


def on_cpu() -> bool:
    return ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64)


SERIAL_BELOW_ELEMENTS = 600
"""Worlds with fewer elements run their loops serially on any CPU thread count. A substep of
the wall's box on two threads, serial against parallel (same bits): 150 elements 0.116 against
0.197 ms, 300: 0.205 against 0.292, 525: 0.395 against 0.465, 675: 0.495 against 0.527,
975: 0.694 against 0.550 ms."""


def serial_loops(n_elements: int | None = None) -> bool:
    """Whether the solver's parallel loops should run serially: on a CPU without fast math,
    with one thread or for a world of fewer than SERIAL_BELOW_ELEMENTS elements (None: a loop
    whose length is not the world's, such as the debris pool's)."""
    cfg = ti.lang.impl.current_cfg()
    small = n_elements is not None and n_elements < SERIAL_BELOW_ELEMENTS
    return on_cpu() and (cfg.cpu_max_num_threads == 1 or small) and not cfg.fast_math
