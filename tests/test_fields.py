"""The packed copies of ti_sim/fields.py: a set of fields to numpy and back through one flat
buffer, against Taichi's own per-field to_numpy, bit for bit."""
import numpy as np
import taichi as ti

from ti_sim.fields import read_fields, write_fields


class Holder:
    """Fields of every kind the project packs: 0-D, 1-D and 2-D, scalar and vector, f32 and i32."""

    def __init__(self):
        self.count = ti.field(ti.i32, ())
        self.speed = ti.field(ti.f32, ())
        self.pool_x = ti.Vector.field(3, ti.f32, 500)
        self.pool_id = ti.field(ti.i32, 500)
        self.table = ti.field(ti.f32, (7, 5))
        self.pairs = ti.Vector.field(2, ti.i32, (40, 3))
        self.big = ti.field(ti.f32, 1 << 21)  # 8 MiB: the set's buffer comes in huge pages


def test_packed_copies_are_exact_and_pools_copy_their_used_rows(arch):
    """Random bits in every field (NaN payloads and negative zeros included), in a set large
    enough for read_fields' huge-page buffer, read back as to_numpy reads them; with `used`,
    a pool comes back cut to its first rows, the rest as before; write_fields of a read
    restores every field, and of a cut pool zeros its tail."""
    rng = np.random.default_rng(3)
    h = Holder()
    fields = dict(vars(h))
    arrays = {}
    for name, f in fields.items():
        shape = tuple(f.shape) + ((f.n,) if isinstance(f, ti.lang.matrix.MatrixField) else ())
        bits = rng.integers(-2 ** 31, 2 ** 31, size=shape, dtype=np.int64).astype(np.int32)
        arrays[name] = bits.view(np.float32) if f.dtype == ti.f32 else bits
        f.from_numpy(arrays[name])
    got = read_fields(h)
    for name, f in fields.items():
        assert np.array_equal(got[name].view(np.int32), f.to_numpy().view(np.int32)), name

    cut = read_fields(h, {"pool_x": 123, "pool_id": 0})
    assert cut["pool_x"].shape == (123, 3) and cut["pool_id"].shape == (0,)
    assert np.array_equal(cut["pool_x"].view(np.int32), arrays["pool_x"][:123].view(np.int32))
    for name in ("count", "speed", "table", "pairs", "big"):
        assert np.array_equal(cut[name].view(np.int32), arrays[name].view(np.int32)), name

    for f in fields.values():
        f.fill(0)
    write_fields(h, got)
    for name, f in fields.items():
        assert np.array_equal(f.to_numpy().view(np.int32), arrays[name].view(np.int32)), name
    write_fields(h, cut)
    pool = h.pool_x.to_numpy()
    assert np.array_equal(pool[:123].view(np.int32), arrays["pool_x"][:123].view(np.int32))
    assert not pool[123:].any() and not h.pool_id.to_numpy().any()
