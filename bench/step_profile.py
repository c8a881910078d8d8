"""Where one training step's time goes: ``torch.profiler`` events of :meth:`MemberTrainer.step` sorted into categories.

``MemberTrainer.step`` marks its three parts with ``torch.profiler.record_function``: ``step/sample`` (the
minibatches), ``step/forward_backward`` (losses, their backward pass and the member chunks) and ``step/update``
(divergence check, target EMA, Adam). Every profiled operator's *self* CPU time (the time in it, not in the operators
it calls) goes to one category:

* ``matrix products``: ``aten::mm``, ``addmm``, ``bmm``, ``baddbmm`` (forward and backward);
* ``casts``: dtype conversions (``aten::_to_copy`` and the ``copy_`` it runs), e.g. float32 weights to bfloat16;
* ``elementwise / normalisation``: every other operator of the forward and backward pass (GELU, LayerNorm, the
  expectile and AWR terms, the reductions), compiled kernels (inductor's fused ones) included;
* ``optimiser``: the operators of ``step/update`` but the target EMA's;
* ``target update``: ``aten::lerp_`` in ``step/update``;
* ``sampling``: everything in ``step/sample``;
* ``other / Python``: the step's wall time less all of the above (the interpreter between kernels, the profiler's own
  cost, dispatch).

:func:`profile_step` returns seconds per step by category; :func:`category_of` is the rule for one event.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["CATEGORIES", "MATMUL_OPS", "category_of", "profile_step"]

MATMUL_OPS = frozenset({"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm"})
CAST_OPS = frozenset({"aten::_to_copy"})
CATEGORIES = (
    "matrix products",
    "elementwise / normalisation",
    "casts",
    "optimiser",
    "target update",
    "sampling",
    "other / Python",
)
_REGIONS = ("step/sample", "step/forward_backward", "step/update")


def _ancestors(event: Any) -> list[str]:
    names = []
    parent = event.cpu_parent
    while parent is not None:
        names.append(parent.name)
        parent = parent.cpu_parent
    return names


def category_of(name: str, ancestors: list[str]) -> str | None:
    """The category of an operator ``name`` whose enclosing events are ``ancestors`` (innermost first); ``None`` for
    the step's own region markers and what lies outside every region."""
    if name in _REGIONS:
        return None
    region = next((a for a in ancestors if a in _REGIONS), None)
    if region is None:
        return None
    if region == "step/sample":
        return "sampling"
    if region == "step/update":
        return "target update" if name == "aten::lerp_" else "optimiser"
    if name in MATMUL_OPS:
        return "matrix products"
    if name in CAST_OPS or (name == "aten::copy_" and ancestors and ancestors[0] in CAST_OPS):
        return "casts"
    return "elementwise / normalisation"


def profile_step(step: Callable[[], Any], steps: int = 5, sync: Callable[[], None] = lambda: None) -> dict[str, float]:
    """Seconds per call of ``step`` by category (:data:`CATEGORIES`), over ``steps`` profiled calls, and ``total``
    (the wall time per call under the profiler)."""
    import time

    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        start = time.perf_counter()
        for _ in range(steps):
            step()
        sync()
        wall = time.perf_counter() - start
    seconds = dict.fromkeys(CATEGORIES, 0.0)
    for event in prof.events():
        category = category_of(event.name, _ancestors(event))
        if category is not None:
            seconds[category] += event.self_cpu_time_total / 1e6
    counted = sum(seconds.values())
    seconds["other / Python"] = max(0.0, wall - counted)
    result = {name: value / steps for name, value in seconds.items()}
    result["total"] = wall / steps
    return result
