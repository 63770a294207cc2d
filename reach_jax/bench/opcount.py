"""The operations a JAX program must execute, counted on its jaxpr: the numerator of ``reach-jax bench floor``.

:func:`count_ops` walks the jaxpr of a program and counts its floating-point operations, transcendental
calls and compulsory bytes (the arguments read and the results written once), multiplying loop bodies
by their trip counts. :func:`xla_cost` asks XLA's own cost analysis, for a cross-check.

Counting conventions (per element of the output unless said otherwise):

* ``flops``: add, sub, mul, div, rem, neg, max, min, abs, sign, floor, ceil,
  round, square, nextafter: 1 each; ``clamp``: 2 (a max and a min);
  ``integer_pow`` x**y: the multiplies of binary exponentiation, as jax
  lowers it (y = 2: 1, 3: 2, 4: 2, 5: 3; y − 1 for y ≤ 3), plus one division
  for y < 0; ``dot_general``: 2 · (batch · free · free · contracting) = 2 ·
  output elements · contracting size; reductions (reduce_sum/max/min/prod,
  argmax, argmin) and scatter-add: the *input* (update) elements; cumulative
  sums, products, max and min: the elements.
* ``transcendentals``: sin, cos, tan, exp, exp2, log, log1p, expm1, tanh,
  logistic, sqrt, rsqrt, cbrt, pow, atan2, asin, acos, atan, the hyperbolic
  ones, erf, erfc, erf_inv, lgamma, digamma and the other special functions:
  1 each, kept apart from ``flops`` (XLA does the same).
* ``other``: comparisons, logical and bit ops, ``select_n``, ``is_finite``,
  ``reduce_and``/``reduce_or``, ``sort`` (elements · ⌈log₂ n⌉): work that is
  not floating-point arithmetic, counted apart and left out of the compute
  floor unless asked (:func:`reach_jax.bench.floor.floor` ``include_other``).
* Data movement costs nothing here: reshapes, broadcasts, slices, gathers,
  concatenations, ``convert_element_type``, ``stop_gradient``.
* Sub-programs are counted where they run: ``jit``/``pjit``, ``closed_call``,
  ``remat``, ``custom_jvp_call`` and ``custom_vjp_call`` (the primal program;
  derivative rules are not part of a forward call) once; ``cond``: the
  branch with the most flops + transcendentals (an upper bound; under
  ``vmap`` a batched predicate turns ``cond`` into ``select_n`` of both
  branches, and both are counted, as both run); ``scan``: body × ``length``;
  ``while``: body × trip count and cond × (trip count + 1) where the trip
  count can be read from the program (a counter with a literal or constant
  start and step compared with a constant bound: the loop ``lax.fori_loop``
  emits for a traced bound, or a hand-written ``lax.while_loop``), else one
  iteration and ``while_trip_unknown=True``; ``shard_map``: body × the number
  of shards; ``custom_linear_solve``: its ``solve`` program.
* Anything else is not guessed: it lands in ``unknown`` (name → times it
  runs), with the sub-programs of an unknown higher-order primitive counted
  once each. ``custom_lin`` (in a ``jax.linearize``\\ d program) has no
  program to walk and is always unknown.

This counts what the program says, before XLA: XLA's simplifier may remove
some of it (x·1, common subexpressions), and on CPU its fusion duplicates
shared producers into each consumer (:mod:`reach_jax._util.linalg`), so the
instructions executed can be more. The floor uses the program's count.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import Counter

import jax
import numpy as np
from jax.extend import core as jcore

# ----------------------------------------------------------------------------- primitive tables

_FLOP1 = frozenset(
    {
        "add", "add_any", "sub", "mul", "div", "rem", "neg", "max", "min", "abs", "sign",
        "floor", "ceil", "round", "square", "nextafter", "copysign", "mulhi",
    }
)  # fmt: skip
_TRANSCENDENTAL = frozenset(
    {
        "sin", "cos", "tan", "exp", "exp2", "log", "log1p", "expm1", "tanh", "logistic",
        "sqrt", "rsqrt", "cbrt", "pow", "atan2", "asin", "acos", "atan", "sinh", "cosh",
        "asinh", "acosh", "atanh", "erf", "erfc", "erf_inv", "lgamma", "digamma", "polygamma",
        "igamma", "igammac", "igamma_grad_a", "random_gamma_grad", "bessel_i0e", "bessel_i1e",
        "zeta", "regularized_incomplete_beta",
    }
)  # fmt: skip
_OTHER = frozenset(
    {
        "eq", "ne", "lt", "le", "gt", "ge", "eq_to", "lt_to", "le_to", "and", "or", "not", "xor",
        "select_n", "is_finite", "shift_left", "shift_right_logical", "shift_right_arithmetic",
        "population_count", "clz", "reduce_precision",
    }
)  # fmt: skip
_REDUCE = frozenset({"reduce_sum", "reduce_max", "reduce_min", "reduce_prod", "argmax", "argmin"})
_WINDOW = frozenset({"reduce_window_sum", "reduce_window_max", "reduce_window_min"})
_REDUCE_OTHER = frozenset({"reduce_and", "reduce_or", "reduce_xor"})
_CUMULATIVE = frozenset({"cumsum", "cumprod", "cummax", "cummin"})
_SCATTER_ARITH = frozenset(
    {"scatter-add", "scatter_add", "scatter-mul", "scatter_mul", "scatter-min", "scatter_min",
     "scatter-max", "scatter_max", "scatter-sub", "scatter_sub"}
)  # fmt: skip
_MOVEMENT = frozenset(
    {
        "broadcast_in_dim", "reshape", "squeeze", "expand_dims", "transpose", "slice", "dynamic_slice",
        "dynamic_update_slice", "concatenate", "stack", "unstack", "split", "tile", "pad", "gather", "scatter",
        "rev", "iota", "convert_element_type", "bitcast_convert_type", "copy", "copy_p", "device_put",
        "optimization_barrier", "stop_gradient", "sharding_constraint", "mesh_cast", "reshard", "pvary", "real",
        "imag", "conj", "complex", "empty", "empty2", "tie", "dce_sink", "axis_index", "to_edtype", "from_edtype",
    }
)  # fmt: skip
# Call-like primitives: the key of the program they run once, on their own operands.
_CALLS = {
    "jit": "jaxpr",
    "pjit": "jaxpr",
    "closed_call": "call_jaxpr",
    "core_call": "call_jaxpr",
    "xla_call": "call_jaxpr",
    "remat": "jaxpr",
    "remat2": "jaxpr",
    "checkpoint": "jaxpr",
    "custom_jvp_call": "call_jaxpr",
    "custom_vjp_call": "call_jaxpr",
    "custom_vjp_call_jaxpr": "fun_jaxpr",
}
_FOLD = {  # scalar constant folding, enough to read loop bounds
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "max": max,
    "min": min,
    "neg": lambda a: -a,
}


# ----------------------------------------------------------------------------- the count


@dataclasses.dataclass(frozen=True)
class OpCount:
    """Operation and byte counts of one call of a program (see the module docstring for what counts).

    Attributes:
        flops: floating-point (and integer) arithmetic operations.
        transcendentals: transcendental function evaluations, apart from ``flops``.
        other: comparisons, selects, logical and bit operations.
        bytes_in: bytes of all inputs (arguments and the program's closed-over constants).
        bytes_out: bytes of all outputs.
        bytes_io: ``bytes_in + bytes_out``: the compulsory memory traffic of one call.
        unknown: primitives not counted, name → number of times they run.
        while_trip_unknown: True if some ``while`` loop's trip count could not be read
            from the program (counted as one iteration).
        by_primitive: flops + transcendentals + other per primitive name (where the work is).
    """

    flops: int
    transcendentals: int
    other: int
    bytes_in: int
    bytes_out: int
    bytes_io: int
    unknown: dict[str, int] = dataclasses.field(default_factory=dict)
    while_trip_unknown: bool = False
    by_primitive: dict[str, int] = dataclasses.field(default_factory=dict)

    def per_lane(self, lanes: int) -> dict[str, float]:
        """Counts divided by ``lanes`` (the batch of a vmapped program): flops, transcendentals, other, bytes."""
        return {
            "flops": self.flops / lanes,
            "transcendentals": self.transcendentals / lanes,
            "other": self.other / lanes,
            "bytes_io": self.bytes_io / lanes,
        }

    def to_dict(self) -> dict:
        """JSON-ready dict (``dataclasses.asdict``)."""
        return dataclasses.asdict(self)


class _Tally:
    """Mutable counts of one (sub-)program; ``add`` merges a child scaled by its trip count."""

    def __init__(self):
        self.flops = self.transcendentals = self.other = 0
        self.unknown: Counter = Counter()
        self.by_primitive: Counter = Counter()
        self.trip_unknown = False

    def op(self, name: str, flops: int = 0, transcendentals: int = 0, other: int = 0):
        self.flops += flops
        self.transcendentals += transcendentals
        self.other += other
        if flops or transcendentals or other:
            self.by_primitive[name] += flops + transcendentals + other

    def add(self, child: _Tally, times: int = 1):
        self.flops += child.flops * times
        self.transcendentals += child.transcendentals * times
        self.other += child.other * times
        for k, v in child.unknown.items():
            self.unknown[k] += v * times
        for k, v in child.by_primitive.items():
            self.by_primitive[k] += v * times
        self.trip_unknown |= child.trip_unknown

    def key(self):
        return (self.flops + self.transcendentals, self.other)


def _size(aval) -> int:
    shape = getattr(aval, "shape", None)
    return 0 if shape is None else math.prod(shape)


def _nbytes(aval) -> int:
    dtype = getattr(aval, "dtype", None)
    return _size(aval) * int(getattr(dtype, "itemsize", 0) or 0)


def _as_closed(j):
    """(Jaxpr, consts) of a ClosedJaxpr or an open Jaxpr."""
    if hasattr(j, "consts"):
        return j.jaxpr, list(j.consts)
    return j, []


def _scalar(x):
    """A Python number for a concrete scalar, else None."""
    if getattr(x, "shape", ()) != ():
        return None  # never copy a large constant to the host just to look at it
    try:
        a = np.asarray(x)
    except Exception:  # noqa: BLE001 - tracers, tokens, extended dtypes
        return None
    if a.shape != () or a.dtype.kind not in "biuf":
        return None
    return a.item()


def _known(v, env):
    if isinstance(v, jcore.Literal):
        return _scalar(v.val)
    return env.get(v)


def _int_pow_muls(y: int) -> int:
    k = abs(int(y))
    muls = 0 if k == 0 else (k.bit_length() - 1) + (bin(k).count("1") - 1)
    return muls + (1 if y < 0 else 0)


def _count(j, known_in=None) -> _Tally:
    """Count a (Closed)Jaxpr; ``known_in``: concrete scalar values of its invars (None where unknown)."""
    jaxpr, consts = _as_closed(j)
    env = {}
    for v, c in zip(jaxpr.constvars, consts):
        s = _scalar(c)
        if s is not None:
            env[v] = s
    for v, k in zip(jaxpr.invars, known_in or ()):
        if k is not None:
            env[v] = k
    t = _Tally()
    for eqn in jaxpr.eqns:
        _count_eqn(eqn, env, t)
    return t


def _count_eqn(eqn, env, t: _Tally):
    name = eqn.primitive.name
    p = eqn.params
    ins = [_known(v, env) for v in eqn.invars]
    if name in _FOLD and len(eqn.outvars) == 1 and all(k is not None for k in ins):
        env[eqn.outvars[0]] = _FOLD[name](*ins)
    elif name == "convert_element_type" and ins and ins[0] is not None:
        env[eqn.outvars[0]] = _scalar(np.asarray(ins[0]).astype(p["new_dtype"]))
    n = _size(eqn.outvars[0].aval) if eqn.outvars else 0

    if name in _FLOP1:
        t.op(name, flops=n)
    elif name == "clamp":
        t.op(name, flops=2 * n)
    elif name == "integer_pow":
        t.op(name, flops=_int_pow_muls(p["y"]) * n)
    elif name in _TRANSCENDENTAL:
        t.op(name, transcendentals=n)
    elif name in _OTHER:
        t.op(name, other=n)
    elif name == "dot_general":
        (lc, _), _ = p["dimension_numbers"]
        lhs = eqn.invars[0].aval.shape
        t.op(name, flops=2 * n * math.prod(lhs[d] for d in lc))
    elif name in _REDUCE:
        t.op(name, flops=_size(eqn.invars[0].aval))
    elif name == "conv_general_dilated":
        rhs = eqn.invars[1].aval.shape
        out_feature = p["dimension_numbers"].rhs_spec[0]
        t.op(name, flops=2 * n * math.prod(rhs) // max(rhs[out_feature], 1))
    elif name in _WINDOW:
        t.op(name, flops=n * math.prod(p["window_dimensions"]))
    elif name in _REDUCE_OTHER:
        t.op(name, other=_size(eqn.invars[0].aval))
    elif name in _CUMULATIVE:
        t.op(name, flops=n)
    elif name == "cumlogsumexp":
        t.op(name, flops=n, transcendentals=2 * n)
    elif name in _SCATTER_ARITH:
        t.op(name, flops=_size(eqn.invars[2].aval))
    elif name == "sort":
        dim = eqn.invars[0].aval.shape[p["dimension"]]
        t.op(name, other=_size(eqn.invars[0].aval) * max(1, math.ceil(math.log2(max(dim, 1)))))
    elif name in _MOVEMENT:
        pass
    elif name in _CALLS and _CALLS[name] in p:
        t.add(_count(p[_CALLS[name]], ins))
    elif name == "cond":
        branches = [_count(b, ins[1:]) for b in p["branches"]]
        if ins[0] is not None:  # a constant index: the branch that runs
            t.add(branches[int(np.clip(ins[0], 0, len(branches) - 1))])
        else:
            t.add(max(branches, key=_Tally.key))
    elif name == "scan":
        nc = p.get("num_consts", 0)  # absent in some jax versions: then no constant is propagated
        t.add(_count(p["jaxpr"], ins[:nc]), p["length"])
    elif name == "while":
        _count_while(eqn, ins, t)
    elif name == "shard_map":
        mesh = p["mesh"]
        axes = p.get("manual_axes") or p.get("newly_manual_axes") or p.get("axis_names") or ()
        shards = math.prod(mesh.shape[a] for a in axes) if axes else mesh.size
        t.add(_count(p["jaxpr"]), shards)
    elif name == "custom_linear_solve":
        t.add(_count(p["jaxprs"].solve))
    else:
        t.unknown[name] += 1
        for sub in jcore.jaxprs_in_params(p):
            t.add(_count(sub))


def _ceil_div(a, b):
    if isinstance(a, int) and isinstance(b, int):
        return -((-a) // b)
    return math.ceil(a / b)


def _trips(op: str, i0, step, bound):
    """Iterations of ``while i OP bound: i += step``; None if infinite or not of that form."""
    n = _trips_raw(op, i0, step, bound)
    return None if n is None else int(n)


def _trips_raw(op, i0, step, bound):
    if step == 0:
        return None
    if op == "lt":
        return max(0, _ceil_div(bound - i0, step)) if step > 0 else (0 if i0 >= bound else None)
    if op == "le":
        return max(0, (bound - i0) // step + 1) if step > 0 else (0 if i0 > bound else None)
    if op == "gt":
        return max(0, _ceil_div(i0 - bound, -step)) if step < 0 else (0 if i0 <= bound else None)
    if op == "ge":
        return max(0, (i0 - bound) // -step + 1) if step < 0 else (0 if i0 < bound else None)
    if op == "ne":
        q, r = divmod(bound - i0, step)
        return int(q) if r == 0 and q >= 0 else None
    return None


_FLIP = {"lt": "gt", "gt": "lt", "le": "ge", "ge": "le", "ne": "ne"}


def _while_trip_count(eqn, ins):
    """Trip count of a ``while`` eqn read from its cond and body programs, or None."""
    p = eqn.params
    cn, bn = p["cond_nconsts"], p["body_nconsts"]
    init = ins[cn + bn :]
    cj, cconsts = _as_closed(p["cond_jaxpr"])
    bj, bconsts = _as_closed(p["body_jaxpr"])
    cenv = {v: s for v, s in zip(cj.constvars, map(_scalar, cconsts)) if s is not None}
    cenv.update({v: k for v, k in zip(cj.invars[:cn], ins[:cn]) if k is not None})
    carry_pos = {v: i for i, v in enumerate(cj.invars[cn:])}
    scratch = _Tally()
    for e in cj.eqns[:-1]:  # fold the constants computed before the comparison; follow casts of the counter
        _count_eqn(e, cenv, scratch)
        v = e.invars[0] if e.invars else None
        if e.primitive.name in ("convert_element_type", "copy") and isinstance(v, jcore.Var) and v in carry_pos:
            carry_pos[e.outvars[0]] = carry_pos[v]
    if not cj.eqns:
        return None
    last = cj.eqns[-1]
    if last.outvars[0] is not cj.outvars[0] or last.primitive.name not in _FLIP:
        return None
    op, (a, b) = last.primitive.name, last.invars

    def side(v):
        if not isinstance(v, jcore.Literal) and v in carry_pos:
            return "carry", carry_pos[v]
        k = _known(v, cenv)
        return ("const", k) if k is not None else (None, None)

    (ka, va), (kb, vb) = side(a), side(b)
    if ka != "carry":
        (ka, va), (kb, vb), op = (kb, vb), (ka, va), _FLIP[op]
    if ka != "carry" or kb is None:
        return None
    bj_out = bj.outvars
    if kb == "carry" and bj_out[va] is bj.invars[bn + va] and bj_out[vb] is not bj.invars[bn + vb]:
        (va, vb), op = (vb, va), _FLIP[op]  # the first operand is the invariant bound
    benv = {v: s for v, s in zip(bj.constvars, map(_scalar, bconsts)) if s is not None}
    benv.update({v: k for v, k in zip(bj.invars[:bn], ins[cn : cn + bn]) if k is not None})
    bcarry = bj.invars[bn:]
    if kb == "carry":  # a loop-invariant bound carried along (fori_loop's upper)
        if bj.outvars[vb] is not bcarry[vb] or init[vb] is None:
            return None
        vb = init[vb]
    i0 = init[va]
    upd = next((e for e in bj.eqns if e.outvars and e.outvars[0] is bj.outvars[va]), None)
    if i0 is None or upd is None or upd.primitive.name not in ("add", "sub"):
        return None
    x, y = upd.invars
    if y is bcarry[va] and upd.primitive.name == "add":
        x, y = y, x
    step = _known(y, benv)
    if x is not bcarry[va] or step is None:
        return None
    return _trips(op, i0, step if upd.primitive.name == "add" else -step, vb)


def _count_while(eqn, ins, t: _Tally):
    p = eqn.params
    cn, bn = p["cond_nconsts"], p["body_nconsts"]
    trips = _while_trip_count(eqn, ins)
    body = _count(p["body_jaxpr"], list(ins[cn : cn + bn]))
    cond = _count(p["cond_jaxpr"], list(ins[:cn]))
    if trips is None:
        t.trip_unknown = True
        trips = 1
    t.add(body, trips)
    t.add(cond, trips + 1)


def count_jaxpr(closed_jaxpr) -> OpCount:
    """:func:`count_ops` of an already traced ``ClosedJaxpr`` (e.g. from ``jax.make_jaxpr``)."""
    jaxpr, consts = _as_closed(closed_jaxpr)
    t = _count(closed_jaxpr)
    b_in = sum(_nbytes(v.aval) for v in jaxpr.invars) + sum(int(getattr(c, "nbytes", 0)) for c in consts)
    b_out = sum(_nbytes(v.aval) for v in jaxpr.outvars)
    return OpCount(
        flops=t.flops,
        transcendentals=t.transcendentals,
        other=t.other,
        bytes_in=b_in,
        bytes_out=b_out,
        bytes_io=b_in + b_out,
        unknown=dict(sorted(t.unknown.items())),
        while_trip_unknown=t.trip_unknown,
        by_primitive=dict(t.by_primitive.most_common()),
    )


def count_ops(fn, *args, **kwargs) -> OpCount:
    """Count the work of one call ``fn(*args, **kwargs)`` from its jaxpr (conventions: module docstring).

    Args:
        fn: any JAX-traceable function (jitted or not; vmapped for a batch).
        args: its arguments: arrays, pytrees of arrays, or ``jax.ShapeDtypeStruct``
            (only shapes and dtypes matter, except for concrete values that are
            closed over).
        kwargs: closed over with ``functools.partial``, so static: hashable
            settings such as ``hand="right"`` or ``options=SolverOptions()``
            (an array passed this way becomes a constant of the program and
            its bytes count as input).

    Returns:
        :class:`OpCount` for the whole call (divide by the batch for per lane:
        :meth:`OpCount.per_lane`). ``bytes_io`` counts every argument leaf, so
        an array that the program does not read (or reads only in part, like a
        table lookup) still counts in full.
    """
    f = functools.partial(fn, **kwargs) if kwargs else fn
    return count_jaxpr(jax.make_jaxpr(f)(*args))


# ----------------------------------------------------------------------------- XLA's count


def xla_cost(fn, *args, **kwargs) -> dict:
    """XLA's cost analysis of ``jax.jit(fn)`` compiled for ``args`` (kwargs closed over, as in :func:`count_ops`).

    Returns ``{"flops", "transcendentals", "bytes_accessed"}`` (floats; 0 where
    XLA reports none). ``cost_analysis()`` returned a list of per-computation
    dicts in older jax and a dict in newer; both are read (the first entry).

    How it differs from :func:`count_ops` (as of jax 0.10.2 on CPU):

    * A ``while`` body, and so a ``scan`` or ``fori_loop`` (both lower to a
      while), is counted **once**, not times the trip count: a 10-trip
      ``fori_loop`` of ``c * 2 + 1`` over 1,000 elements reports 2,002 flops,
      not 20,000. XLA's figure of a looped solver is one iteration's.
    * Comparisons, ``select`` and ``convert`` count as 1 flop each (here:
      ``other``, and free); ``sqrt``/``rsqrt`` are transcendentals in both.
    * It counts the optimised, fused program: simplified away operations are
      gone, and producers that fusion duplicates into several consumers count
      several times.
    * ``bytes accessed`` sums every fused operation's operands and results,
      intermediates included, so it is not the compulsory ``bytes_io``.
    """
    f = functools.partial(fn, **kwargs) if kwargs else fn
    cost = jax.jit(f).lower(*args).compile().cost_analysis()
    if isinstance(cost, list | tuple):
        cost = cost[0] if cost else {}
    cost = cost or {}
    return {
        "flops": float(cost.get("flops", 0.0)),
        "transcendentals": float(cost.get("transcendentals", 0.0)),
        "bytes_accessed": float(cost.get("bytes accessed", 0.0)),
    }
