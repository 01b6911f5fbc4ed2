"""The neighbour search: a hashed uniform grid of the elements and their Verlet lists.

Both are rebuilt together, in the substep after some element moved more than skin / 2 since
the last build. `walk` visits the binned elements near a point; the Verlet lists, the
projectiles and the debris all find their elements through it.
"""
import math

import taichi as ti

from .dispatch import on_cpu, serial_loops

NEIGHBOR_SKIN = 0.25
"""Verlet skin as a fraction of the mean element radius: larger means fewer rebuilds but more
candidates per element."""


@ti.data_oriented
class NeighborGrid:
    """Hash grid (cells of one element diameter) and Verlet lists of contact candidates
    within r_i + r_j + skin.

    cell_count (table_size,) i32 and cell_items (table_size, cell_capacity) i32: the buckets,
    each sorted by element index; grid_cell (N, 3) i32: the cell each element was binned in;
    in_grid (N,) i32: 0 when its bucket was full (it then takes no contacts, since nothing
    walking the grid can find it and a one-sided contact would make energy); neighbors
    (N, neighbor_capacity) i32 with neighbor_count (N,); overflow () i32: elements or
    candidates that did not fit; rebuilds () i32: builds since the reset."""

    def __init__(self, model, state, solver):
        self.model, self.state = model, state
        n = model.n_elements
        self.skin = NEIGHBOR_SKIN * model.mean_radius
        self.cell_size = 2.0 * model.max_radius
        self.table_size = 1 << max(4, int(math.ceil(math.log2(2 * n))))
        self.cell_capacity = solver.cell_capacity
        self.cell_count = ti.field(ti.i32, self.table_size)
        self.cell_items = ti.field(ti.i32, (self.table_size, solver.cell_capacity))
        self.grid_cell = ti.Vector.field(3, ti.i32, n)
        self.in_grid = ti.field(ti.i32, n)
        self.neighbor_capacity = solver.neighbor_capacity
        self.neighbor_count = ti.field(ti.i32, n)
        self.neighbors = ti.field(ti.i32, (n, solver.neighbor_capacity))
        self.binned_u = ti.Vector.field(3, ti.f32, n)
        self.drift_exceeded = ti.field(ti.i32, ())
        self.rebuild = ti.field(ti.i32, ())
        self.rebuilds = ti.field(ti.i32, ())
        self.overflow = ti.field(ti.i32, ())
        # Who empties the buckets before a rebuild: on the CPU the serial decide() in place (a
        # parallel task costs 16-22 us of dispatch, more than the memset); on a GPU one thread
        # would write the whole table alone, so a parallel loop in stage_insert does it
        self.clear_in_decide = on_cpu()
        self.serial = serial_loops(model.n_elements)  # ti.static: see dispatch.py

    @ti.func
    def clear(self):
        """Nothing binned: the next substep builds the grid and lists anew."""
        self.drift_exceeded[None] = 1
        self.rebuilds[None] = 0
        self.overflow[None] = 0

    def invalidate(self):
        """Positions jumped (set from outside): rebuild in the next substep."""
        self.drift_exceeded[None] = 1

    @ti.func
    def position(self, i):
        return self.model.rest_position[i] + self.state.u[i]

    @ti.func
    def cell_of(self, p):
        return ti.floor(p / self.cell_size, ti.i32)

    @ti.func
    def bucket_of(self, c):
        h = (c[0] * 73856093) ^ (c[1] * 19349663) ^ (c[2] * 83492791)
        return h & (self.table_size - 1)

    @ti.func
    def walk(self, p, reach, visit: ti.template(), ctx, acc):
        """acc = visit(j, ctx, acc) for every element j binned in a cell within `reach` of
        point p, cell by cell and in index order within a cell (repeatable sums). Elements sit
        within skin / 2 of where they were binned: a caller adds that to its reach."""
        lo, hi = self.cell_of(p - reach), self.cell_of(p + reach)
        # nested loops, not ti.ndrange: it splits its flattened index with integer divisions
        for cx in range(lo[0], hi[0] + 1):
            for cy in range(lo[1], hi[1] + 1):
                for cz in range(lo[2], hi[2] + 1):
                    cell = ti.Vector([cx, cy, cz])
                    h = self.bucket_of(cell)
                    for s in range(ti.min(self.cell_count[h], self.cell_capacity)):
                        j = self.cell_items[h, s]
                        if (self.grid_cell[j] == cell).all():  # not another cell hashed to this bucket
                            acc = visit(j, ctx, acc)
        return acc

    @ti.func
    def decide(self):
        """Serial: whether this substep rebuilds, and if so (on the CPU) the buckets emptied."""
        self.rebuild[None] = self.drift_exceeded[None]
        if self.rebuild[None]:
            self.drift_exceeded[None] = 0
            self.rebuilds[None] += 1
            if ti.static(self.clear_in_decide):
                for h in range(self.table_size):
                    self.cell_count[h] = 0

    @ti.func
    def stage_insert(self):
        if ti.static(not self.clear_in_decide):
            for h in range(self.table_size):
                if self.rebuild[None]:
                    self.cell_count[h] = 0
        ti.loop_config(serialize=self.serial)
        for i in range(self.model.n_elements):
            if self.rebuild[None]:
                cell = self.cell_of(self.position(i))
                self.grid_cell[i] = cell
                self.binned_u[i] = self.state.u[i]
                h = self.bucket_of(cell)
                slot = ti.atomic_add(self.cell_count[h], 1)
                self.in_grid[i] = 1 if slot < self.cell_capacity else 0
                if slot < self.cell_capacity:
                    self.cell_items[h, slot] = i
                else:
                    ti.atomic_add(self.overflow[None], 1)

    @ti.func
    def stage_sort(self):
        # insertion order depends on threads; sorting each bucket makes force sums repeatable
        ti.loop_config(serialize=self.serial)
        for h in range(self.table_size):
            count = ti.min(self.cell_count[h], self.cell_capacity) if self.rebuild[None] else 0
            for a in range(1, count):
                key = self.cell_items[h, a]
                b = a - 1
                while b >= 0 and self.cell_items[h, b] > key:
                    self.cell_items[h, b + 1] = self.cell_items[h, b]
                    b -= 1
                self.cell_items[h, b + 1] = key

    @ti.func
    def _candidate(self, j, i, count):
        xi, ri = self.position(i), self.model.radius[i]
        if j != i and self.state.alive[j] and (self.position(j) - xi).norm() < ri + self.model.radius[j] + self.skin:
            if count < self.neighbor_capacity:
                self.neighbors[i, count] = j
                count += 1
            else:
                ti.atomic_add(self.overflow[None], 1)
        return count

    @ti.func
    def build_list(self, i):
        """Element i's Verlet list, when this substep rebuilds (after stage_sort; the caller's
        loop over the elements may then read i's own list at once)."""
        if self.rebuild[None]:
            count = 0
            if self.state.alive[i] and self.in_grid[i]:
                reach = self.model.radius[i] + self.model.max_radius + self.skin
                count = self.walk(self.position(i), reach, self._candidate, i, count)
            self.neighbor_count[i] = count

    @ti.func
    def note_drift(self, i):
        """After element i moved: flag a rebuild once it left its skin."""
        if (self.state.u[i] - self.binned_u[i]).norm_sqr() > 0.25 * self.skin * self.skin:
            self.drift_exceeded[None] = 1  # every writer stores 1: no atomic needed
