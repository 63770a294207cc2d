"""The floor of :mod:`reach_jax.bench.floor`: operation counts from jaxprs, XLA's cross-check, device ceilings.

Counts are checked against hand counts of small programs (each number is
derived in a comment), then on the real solver: its count must grow by
exactly the loop body per LM iteration, and no primitive of the solver or the
full posture may go uncounted.
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from reach_jax.batch import select_batch
from reach_jax.bench.floor import device_ceilings, floor, fmt_floor
from reach_jax.bench.opcount import OpCount, count_ops, xla_cost
from reach_jax.selection import MM_RTOL, solve_pelvis_one
from reach_jax.solver import SolverOptions

_N = 10  # elements of the small test arrays
_F32 = jnp.float32


def _x(shape=(_N,), dtype=_F32, fill=1.5):
    return jnp.full(shape, fill, dtype)


# ----------------------------------------------------------------------------- hand-counted programs


def test_matmul_counts_2mnk():
    M, K, N = 3, 5, 7
    c = count_ops(lambda a, b: a @ b, _x((M, K)), _x((K, N)))
    assert (c.flops, c.transcendentals, c.other) == (2 * M * N * K, 0, 0)
    assert c.by_primitive == {"dot_general": 2 * M * N * K}


def test_batched_dot_general_counts_batch_dims():
    B, M, K, N = 4, 3, 5, 2
    c = count_ops(lambda a, b: jnp.einsum("bmk,bkn->bmn", a, b), _x((B, M, K)), _x((B, K, N)))
    assert c.flops == 2 * B * M * N * K


def test_elementwise_chain_exact():
    def f(x, y):
        # mul, add, sub, div, max, sub: 6; x**3: 2 muls; add; abs; add; square; add: 5 → 13 per element
        return (x * y + 3.0) / (x - y) - jnp.maximum(x, 0.0) + x**3 + jnp.abs(y) + jnp.square(x)

    c = count_ops(f, _x(), _x(fill=0.5))
    assert (c.flops, c.transcendentals, c.other) == (13 * _N, 0, 0)
    assert c.by_primitive["integer_pow"] == 2 * _N


def test_integer_pow_binary_exponentiation():
    for y, muls in [(2, 1), (3, 2), (4, 2), (5, 3), (8, 3), (-1, 1), (-3, 3)]:
        assert count_ops(lambda x, y=y: lax.integer_pow(x, y), _x()).flops == muls * _N, y


def test_transcendentals_apart():
    c = count_ops(lambda x: jnp.sin(x) + jnp.exp(x) * jnp.sqrt(x) - jnp.tanh(x), _x())
    assert (c.flops, c.transcendentals) == (3 * _N, 4 * _N)  # add, mul, sub; sin, exp, sqrt, tanh


def test_comparisons_and_selects_are_other():
    c = count_ops(lambda x: jnp.where(x > 0, x, -x), _x())
    assert (c.flops, c.other) == (_N, 2 * _N)  # neg; gt, select_n


def test_reductions_count_input_elements():
    c = count_ops(lambda x: jnp.sum(x, axis=1) + jnp.max(x, axis=1), _x((4, 6)))
    assert c.flops == 24 + 24 + 4  # two reductions of 24 inputs, one add of 4


def test_static_kwargs_are_closed_over():
    def f(x, power=2):
        return lax.integer_pow(x, power)

    assert count_ops(f, _x(), power=3).flops == 2 * _N
    assert count_ops(f, _x(), power=5).flops == 3 * _N


# ----------------------------------------------------------------------------- loops, branches, calls


def _body(i, c):
    return c * 2.0 + 1.0  # 2 flops per element; the counter adds 1 (scalar) per trip in a scan


def test_scan_multiplies_body_by_length():
    def f(x):
        return lax.scan(lambda c, _: (c * 2.0 + 1.0, None), x, None, length=7)[0]

    assert count_ops(f, _x()).flops == 7 * 2 * _N


def test_fori_loop_static_bound_is_a_scan():
    f = lambda x: lax.fori_loop(0, 5, _body, x)  # noqa: E731
    assert "scan" in str(jax.make_jaxpr(f)(_x()))
    c = count_ops(f, _x())
    assert c.flops == 5 * (2 * _N + 1) and not c.while_trip_unknown


def test_fori_loop_traced_bound_is_a_while():
    f = lambda x, n: lax.fori_loop(0, n, _body, x)  # noqa: E731
    assert "while" in str(jax.make_jaxpr(f)(_x(), 5))
    c = count_ops(f, _x(), 5)  # n is traced: the trip count is not in the program
    assert c.while_trip_unknown and c.flops == 2 * _N + 1  # one iteration

    inner = jax.jit(f)  # a traced bound inside, a constant at the call site: read through the call
    c = count_ops(lambda x: inner(x, 6), _x())
    assert not c.while_trip_unknown and c.flops == 6 * (2 * _N + 1)
    assert c.other == 7  # the `lt` of the cond, trips + 1 times


@pytest.mark.parametrize(
    "cond, start, step, trips",
    [
        (lambda i: i < 7, 0, 1, 7),
        (lambda i: i <= 7, 0, 1, 8),
        (lambda i: 7 > i, 1, 2, 3),  # 1, 3, 5
        (lambda i: i >= 0, 9, -1, 10),
        (lambda i: i != 12, 0, 3, 4),
        (lambda i: i < 0, 5, 1, 0),
    ],
)
def test_while_loop_trip_count_from_literals(cond, start, step, trips):
    def f(x):
        return lax.while_loop(lambda c: cond(c[0]), lambda c: (c[0] + step, c[1] * 2.0 + 1.0), (start, x))[1]

    c = count_ops(f, _x())
    assert not c.while_trip_unknown
    assert c.flops == trips * (2 * _N + 1)


def test_while_loop_bound_from_a_constant():
    n = jnp.int32(5)  # closed over: a constant of the program, cast inside the cond

    def f(x):
        return lax.while_loop(lambda c: c[0] < n, lambda c: (c[0] + 1, c[1] * 2.0), (0, x))[1]

    c = count_ops(f, _x())
    assert not c.while_trip_unknown and c.flops == 5 * (_N + 1)


def test_data_dependent_while_is_flagged():
    def f(x):
        return lax.while_loop(lambda c: c[0] < 100.0, lambda c: c * 2.0, x)

    c = count_ops(f, _x())
    assert c.while_trip_unknown and c.flops == _N


def test_nested_loops_multiply():
    def f(x):
        return lax.fori_loop(0, 3, lambda i, c: lax.fori_loop(0, 4, _body, c), x)

    assert count_ops(f, _x()).flops == 3 * (4 * (2 * _N + 1) + 1)


def test_cond_takes_the_larger_branch():
    def f(x):
        return lax.cond(x[0] > 0, lambda y: y * 3.0, lambda y: (y + 1.0) * (y - 1.0) / (y + 2.0), x)

    c = count_ops(f, _x())
    assert c.flops == 5 * _N  # add, sub, mul, add, div
    assert c.other == 1  # the predicate


def test_vmap_scales_by_batch():
    def f(a, x):
        return jnp.tanh(a @ x) * 2.0 + jnp.where(x > 0, x, 0.0)

    a, x, B = _x((4, 4)), _x((4,)), 8
    one = count_ops(f, a, x)
    many = count_ops(jax.vmap(f), _x((B, 4, 4)), _x((B, 4)))
    for k in ("flops", "transcendentals", "other", "bytes_io"):
        assert getattr(many, k) == B * getattr(one, k), k
    assert many.per_lane(B)["flops"] == one.flops


def test_nested_jit_and_custom_jvp_are_recursed():
    @jax.custom_jvp
    def g(y):
        return y * y + 1.0

    g.defjvp(lambda p, t: (g(p[0]), 2.0 * p[0] * t[0]))
    inner = jax.jit(lambda y: jnp.exp(y) * 3.0)
    c = count_ops(lambda x: jax.jit(lambda z: inner(z) + g(z))(x), _x())
    assert "jit" in str(jax.make_jaxpr(lambda x: inner(x))(_x()))
    assert (c.flops, c.transcendentals, c.unknown) == (4 * _N, _N, {})  # mul; mul, add; add


def test_remat_is_recursed():
    c = count_ops(jax.checkpoint(lambda x: jnp.sin(x) * x), _x())
    assert (c.flops, c.transcendentals) == (_N, _N)


def test_bytes_io_is_inputs_plus_outputs():
    x, y, z = _x((10, 3)), jnp.arange(4, dtype=jnp.int32), jnp.array(True)

    def f(x, y, z):
        return jnp.sum(x, axis=0), y * 2, jnp.where(z, x, 0.0).astype(jnp.float16)

    outs = jax.eval_shape(f, x, y, z)
    c = count_ops(f, x, y, z)
    assert c.bytes_in == x.nbytes + y.nbytes + z.nbytes
    assert c.bytes_out == sum(math.prod(o.shape) * o.dtype.itemsize for o in outs)
    assert c.bytes_io == c.bytes_in + c.bytes_out


def test_count_is_json_ready():
    c = count_ops(lambda x: jnp.sin(x) * 2.0, _x())
    d = json.loads(json.dumps(c.to_dict()))
    assert d["flops"] == _N and d["transcendentals"] == _N and d["unknown"] == {}


def test_unknown_primitives_are_listed():
    c = count_ops(lambda k: jax.random.uniform(k, (4,)), jax.random.key(0))
    assert c.unknown  # the PRNG's bit generation is not guessed


# ----------------------------------------------------------------------------- XLA's count


def test_agrees_with_xla_on_a_loop_free_program():
    def f(a, b):
        return jnp.tanh(a @ b) * 2.0 + a - b

    a, b = _x((32, 32)), _x((32, 32), fill=0.25)
    ours, xla = count_ops(f, a, b), xla_cost(f, a, b)
    assert 0.5 <= xla["flops"] / ours.flops <= 2.0
    assert 0.5 <= xla["transcendentals"] / ours.transcendentals <= 2.0
    assert xla["bytes_accessed"] >= 0.99 * ours.bytes_io  # XLA adds intermediates; never less than compulsory


# ----------------------------------------------------------------------------- the real programs


def _lane(dtype=_F32):
    return (
        jnp.asarray([0.3, -0.3, 0.6], dtype),
        jnp.asarray(0.5, dtype),
        jnp.zeros(3, dtype),
        jnp.ones(3, dtype),
    )


def _solve_count(robot, max_iter, starts=1, lanes=None):
    opts = SolverOptions(max_iter=max_iter, starts=starts)
    r = robot.astype(_F32)
    if lanes is None:
        return count_ops(solve_pelvis_one, *_lane(), robot=r, options=opts)
    batch = [jnp.broadcast_to(a, (lanes,) + a.shape) for a in _lane()]
    return count_ops(jax.vmap(lambda t, l, t0, w: solve_pelvis_one(t, l, t0, w, r, "right", opts)), *batch)


def test_solver_count_grows_linearly_with_iterations(robot):
    c1, c4, c8 = (_solve_count(robot, m) for m in (1, 4, 8))
    for c in (c1, c4, c8):
        assert c.unknown == {} and not c.while_trip_unknown
        assert 0 < c.flops < 1e6 and c.transcendentals >= 0 and c.bytes_io > 0
    per_iter = (c4.flops - c1.flops) // 3
    assert per_iter > 100  # the LM step: Jacobian, normal equations, LDLᵀ solve
    assert c8.flops - c4.flops == 4 * per_iter  # exactly the body per iteration
    assert c8.other - c4.other == 4 * (c4.other - c1.other) // 3


def test_solver_count_vmapped_and_two_starts(robot):
    one = _solve_count(robot, 12, starts=1, lanes=8)
    two = _solve_count(robot, 12, starts=2, lanes=8)
    assert one.unknown == {} and two.unknown == {}
    assert np.isfinite(one.per_lane(8)["flops"]) and one.per_lane(8)["flops"] > 1000
    # the second start is a second full run plus the grid search of its start point (2·9² evaluations of f)
    assert 1.5 * one.flops < two.flops < 3.5 * one.flops
    assert one.bytes_io == two.bytes_io


def _shape_only_table(robot, angles=3, distances=4):
    """A ReachTable of the right shapes and zeros: the count depends on shapes only (no IK build)."""
    from reach_jax.table import ReachTable

    return ReachTable(
        distances=jnp.linspace(0.3, 0.7, distances, dtype=_F32),
        angles=jnp.linspace(-1.0, 1.0, angles, dtype=_F32),
        mm=jnp.zeros((angles,) * 3 + (distances,), _F32),
        q=jnp.zeros((angles,) * 3 + (distances, 7), _F32),
        hand="right",
        robot_key=robot.fingerprint(),
    )


@pytest.mark.slow
def test_full_posture_is_counted(robot):
    from reach_jax.arm import ArmIKOptions

    n = 2
    r, tab = robot.astype(_F32), _shape_only_table(robot)
    args = (jnp.tile(_lane()[0], (n, 1)), jnp.full(n, 0.04, _F32), jnp.zeros((n, 3), _F32),
            jnp.zeros((n, 3), _F32), jnp.ones((n, 3), _F32), jnp.zeros(n, _F32), r, tab)  # fmt: skip
    static = dict(hand="right", options=SolverOptions(), ik_options=ArmIKOptions(method="dls"), mm_rtol=MM_RTOL)
    c = count_ops(select_batch, *args, **static)
    assert c.unknown == {} and not c.while_trip_unknown
    assert c.per_lane(n)["flops"] > 10 * _solve_count(robot, 12, starts=2).flops  # the arm IK dominates
    assert c.transcendentals > 0  # the arm's sin/cos
    assert c.bytes_in >= tab.mm.nbytes + tab.q.nbytes


# ----------------------------------------------------------------------------- ceilings and the floor


def test_device_ceilings_quick():
    d = device_ceilings(quick=True, repeat=3)
    for k in ("matmul_flops_per_s", "copy_bytes_per_s", "copy_fresh_bytes_per_s", "matmul_s", "copy_s"):
        assert np.isfinite(d[k]) and d[k] > 0, k
    assert d["copy_bytes"] == 2 * (8 << 20) and d["dtype"] == "float32"
    assert d["matmul_flops_per_s"] == pytest.approx(2 * d["matmul_n"] ** 3 / d["matmul_s"])
    assert device_ceilings(quick=True, repeat=3) == d  # measured once per process


def _made_up(flops, transcendentals, bytes_io, other=0):
    return OpCount(flops, transcendentals, other, bytes_io // 2, bytes_io - bytes_io // 2, bytes_io)


_CEIL = {"matmul_flops_per_s": 1e11, "copy_bytes_per_s": 1e10}


def test_floor_compute_bound():
    d = floor(_made_up(9e9, 1e9, 1e8, other=5e9), _CEIL, measured_s=0.5, lanes=1000)
    assert d["compute_floor_s"] == pytest.approx(0.1)  # 1e10 ops at 1e11 flop/s
    assert d["bandwidth_floor_s"] == pytest.approx(0.01)  # 1e8 B at 1e10 B/s
    assert d["floor_s"] == pytest.approx(0.1) and d["bound"] == "compute"
    assert d["measured_over_floor"] == pytest.approx(5.0)
    assert d["flops_per_lane"] == pytest.approx(9e6) and d["bytes_per_lane"] == pytest.approx(1e5)
    assert d["achieved_flops_per_s"] == pytest.approx(2e10)
    assert floor(_made_up(9e9, 1e9, 1e8, other=5e9), _CEIL, 0.5, 1000, include_other=True)[
        "compute_floor_s"
    ] == pytest.approx(0.15)
    line = fmt_floor("made up", d)
    assert "made up" in line and "compute" in line and "\n" not in line


def test_floor_bandwidth_bound():
    d = floor(_made_up(1e6, 0, 4e9), _CEIL, measured_s=0.8, lanes=10)
    assert d["bound"] == "bandwidth" and d["floor_s"] == pytest.approx(0.4)
    assert d["measured_over_floor"] == pytest.approx(2.0)
    json.dumps(d)
